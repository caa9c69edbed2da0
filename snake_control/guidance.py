"""Path following: waypoint paths, LOS and integral-LOS guidance, and the heading controller that acts
through the gait's joint offset (docs/guidance.md has the laws, their sources and the signs).

- Cross-track error y of the CM from the active segment, positive to the left of the segment's
  direction chi_k (counter-clockwise angles, as the model's).
- LOS (Kelasidi et al., IEEE RAM 2016): theta_ref = chi_k - arctan(y / Delta), look-ahead Delta
  (their rule of thumb: more than twice the robot's length).
- Integral LOS (Kelasidi et al., IEEE T-RO 2017, after Borhaug, Pavlov and Pettersen 2008):
  theta_ref = chi_k - arctan((y + sigma y_int) / Delta), with the anti-windup integral
  dy_int/dt = Delta y / ((y + sigma y_int)^2 + Delta^2), which grows slowly while the error is large.
  It compensates a constant current that LOS leaves as a steady cross-track offset.
- Heading controller: phi_0 = k_theta wrap(theta_bar - theta_ref), saturated at +-max_offset and
  moved at most max_rate per second, so the joint references never jump (the paper's heading
  theta_bar is the mean link angle). The sign: with phi_i = theta_i - theta_(i+1) (eq. 1's D) and
  link n the head, a positive offset bends the body clockwise towards the head and the robot turns
  right (the heading decreases); a heading above the reference needs a positive offset.
- Waypoints: consecutive straight segments; the next one starts when the CM is inside the acceptance
  radius of the segment's end or has passed it along the segment. The path is complete when that
  happens on the last segment.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from snake_sim.arrays import Floats

GUIDANCE_LAWS = ("los", "ilos")
JOINT_OFFSET_RATE = math.radians(40.0)  # rad/s: the joint offset's default slew limit (guidance and controller)


class GuidanceError(ValueError):
    """An impossible path or guidance parameter."""


def wrap(angle: float) -> float:
    """The angle in (-pi, pi]."""
    return math.atan2(math.sin(angle), math.cos(angle))


def slew(current: float, target: float, max_rate: float, dt: float) -> float:
    """``current`` moved towards ``target`` by at most max_rate * dt: how the joint offset changes, in
    the guidance and again in the controller, so phi* never jumps whoever publishes the offset."""
    step = max_rate * max(dt, 0.0)
    return min(current + step, max(current - step, target))


@dataclass(frozen=True)
class PathSpec:
    """A path file's content (SI units: m, rad, rad/s)."""

    waypoints: tuple[tuple[float, float], ...]
    guidance: str = "ilos"
    lookahead: float = 3.0  # m; > 2 robot lengths (1.4 m for the paper's robot)
    sigma: float = 0.4  # integral gain of ILOS
    acceptance_radius: float = 0.5  # m
    heading_gain: float = 0.6  # k_theta, rad of joint offset per rad of heading error
    max_offset: float = math.radians(20.0)  # rad
    max_rate: float = JOINT_OFFSET_RATE  # rad/s: the offset's slew limit (no jump in phi*)

    def __post_init__(self) -> None:
        points = tuple((float(p[0]), float(p[1])) for p in self.waypoints)
        object.__setattr__(self, "waypoints", points)
        if len(points) < 2:
            raise GuidanceError(f"a path needs at least two waypoints, got {len(points)}")
        if not all(math.isfinite(c) for p in points for c in p):
            raise GuidanceError("waypoints must be finite numbers")
        if any(math.hypot(b[0] - a[0], b[1] - a[1]) == 0 for a, b in zip(points, points[1:], strict=False)):
            raise GuidanceError("two consecutive waypoints are the same point")
        if self.guidance not in GUIDANCE_LAWS:
            raise GuidanceError(f"guidance must be one of {', '.join(GUIDANCE_LAWS)}, got {self.guidance!r}")
        for name in ("lookahead", "acceptance_radius", "heading_gain", "max_offset", "max_rate"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise GuidanceError(f"{name} must be a positive number, got {v!r}")
        if not (math.isfinite(self.sigma) and self.sigma >= 0):
            raise GuidanceError(f"sigma must be >= 0, got {self.sigma!r}")

    @property
    def length(self) -> float:
        """The path's length along its segments, m."""
        p = np.asarray(self.waypoints)
        return float(np.hypot(*np.diff(p, axis=0).T).sum())

    @classmethod
    def from_mapping(cls, data: dict) -> PathSpec:
        """From a path file's YAML mapping: angles in degrees there (max_offset, max_rate in deg and deg/s),
        as every file and CLI here."""
        if not isinstance(data, dict):
            raise GuidanceError("a path file must be a mapping with 'waypoints'")
        allowed = {"waypoints", "guidance", "lookahead", "sigma", "acceptance_radius", "heading_gain",
                   "max_offset", "max_rate"}
        unknown = set(data) - allowed
        if unknown:
            raise GuidanceError(f"unknown path keys {sorted(unknown)}; allowed: {sorted(allowed)}")
        waypoints = data.get("waypoints")
        if not isinstance(waypoints, list) or not all(isinstance(p, list | tuple) and len(p) == 2 for p in waypoints):
            raise GuidanceError("waypoints must be a list of [x, y] pairs in m")
        kwargs = {k: data[k] for k in ("guidance", "lookahead", "sigma", "acceptance_radius", "heading_gain")
                  if k in data}
        for key in ("max_offset", "max_rate"):
            if key in data:
                try:
                    kwargs[key] = math.radians(float(data[key]))
                except (TypeError, ValueError):
                    raise GuidanceError(f"{key} must be a number (deg or deg/s), got {data[key]!r}") from None
        try:
            return cls(waypoints=tuple(tuple(p) for p in waypoints), **kwargs)
        except (TypeError, ValueError) as exc:
            raise GuidanceError(str(exc)) from None


@dataclass
class GuidanceState:
    """What a guidance step reports (and /snake/guidance publishes)."""

    segment: int = 0  # active segment (waypoint segment index, 0-based)
    cross_track: float = 0.0  # m, positive left of the segment
    along_track: float = 0.0  # m from the segment's start
    heading_reference: float = 0.0  # rad
    heading: float = 0.0  # theta_bar, rad
    integral: float = 0.0  # y_int of ILOS, m
    offset: float = 0.0  # phi_0, rad
    waypoints_reached: int = 0
    complete: bool = False


@dataclass
class PathFollower:
    """Guidance + heading control for one path; call :meth:`update` with the CM position and heading."""

    spec: PathSpec
    state: GuidanceState = field(default_factory=GuidanceState)
    last_t: float | None = None

    def segment_frame(self, k: int) -> tuple[np.ndarray, float, float]:
        """(start point, course angle, length) of path segment k."""
        a, b = np.asarray(self.spec.waypoints[k]), np.asarray(self.spec.waypoints[k + 1])
        d = b - a
        return a, math.atan2(d[1], d[0]), float(np.hypot(*d))

    def errors(self, position: Floats, k: int) -> tuple[float, float]:
        """(along-track, cross-track) of ``position`` for segment k."""
        a, chi, _ = self.segment_frame(k)
        dx, dy = position[0] - a[0], position[1] - a[1]
        return math.cos(chi) * dx + math.sin(chi) * dy, -math.sin(chi) * dx + math.cos(chi) * dy

    def update(self, t: float, position: Floats, heading: float) -> GuidanceState:
        """Advance the guidance to time t (s) for the CM ``position`` (m) and heading theta_bar (rad)."""
        s = self.state
        dt = 0.0 if self.last_t is None else max(0.0, t - self.last_t)
        self.last_t = t
        last = len(self.spec.waypoints) - 2
        while not s.complete:  # switch segments: inside the acceptance radius of the end, or past it
            along, _ = self.errors(position, s.segment)
            end = self.spec.waypoints[s.segment + 1]
            _, _, length = self.segment_frame(s.segment)
            if math.hypot(position[0] - end[0], position[1] - end[1]) <= self.spec.acceptance_radius or along >= length:
                s.waypoints_reached += 1
                if s.segment == last:
                    s.complete = True
                else:
                    s.segment += 1
                    s.integral = 0.0  # a new line: the old integral is about another direction
                continue
            break
        along, cross = self.errors(position, s.segment)
        _, chi, _ = self.segment_frame(s.segment)
        spec = self.spec
        if spec.guidance == "ilos":
            lead = cross + spec.sigma * s.integral
            s.integral += dt * spec.lookahead * cross / (lead * lead + spec.lookahead**2)
            theta_ref = chi - math.atan((cross + spec.sigma * s.integral) / spec.lookahead)
        else:
            theta_ref = chi - math.atan(cross / spec.lookahead)
        wanted = spec.heading_gain * wrap(heading - theta_ref)  # phi_0 > 0 turns the robot right (module doc)
        wanted = min(spec.max_offset, max(-spec.max_offset, wanted))
        s.offset = slew(s.offset, wanted, spec.max_rate, dt)  # from 0 at the start: no jump either
        s.cross_track, s.along_track, s.heading_reference, s.heading = cross, along, theta_ref, heading
        return s
