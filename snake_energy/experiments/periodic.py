"""The periodic steady state of a swim, and the rest of the swim from it in closed form.

Once the gait has settled, one gait period T maps the state to itself moved by a rigid motion of the
plane: without current the model (eqs. 1-18) is invariant to rotations and translations of the whole
robot and the gait (eq. 19) and PD law (eq. 20) see joint angles only, so
state(t + T) = g(state(t)) with g a rotation by the heading change per cycle beta about the vertical
axis plus a translation. Cycle starts then lie on a regular polygon (beta != 0: a circle of radius
|d| / (2 |sin(beta / 2)|), d the CM displacement per cycle) or a straight line, the energy and the
forward distance per cycle are constant, and the motion inside any later cycle is the stored steady
cycle moved by g^j. With a uniform current the model is invariant to translations only: the
integrator then only calls the swim settled when the heading repeats too (beta = 0).

:class:`SteadyCycle` holds the last integrated cycle (the integrator's accepted steps in it and the
states at its two ends) and answers, for any later time, the state, the joint work E and the forward
distance s; :meth:`SteadyCycle.first_time_at_distance` finds when |p - p(0)| first reaches a distance
(or that it never does, for a swim circling inside a smaller radius).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
MAX_CYCLES = 10_000_000  # beyond this many extrapolated cycles a swim is treated as never arriving
FIRST_BATCH = 64  # cycle starts evaluated at a time at first; the batches double


def _hermite(s: Array | float, h: Array | float, y0, y1, f0, f1):
    return ((2 * s**3 - 3 * s**2 + 1) * y0 + (s**3 - 2 * s**2 + s) * h * f0 + (-2 * s**3 + 3 * s**2) * y1
            + (s**3 - s**2) * h * f1)


@dataclass(frozen=True)
class SteadyCycle:
    """One settled gait cycle [t0, t0 + period] of a swim with ``n`` links.

    ``tau`` (from 0 to period) are its sample times, ``x`` the robot's states there (rows, eq. 18),
    ``E``/``s`` the joint work and forward distance with their rates ``fE``/``fs``; ``origin`` is the
    CM at t = 0 (distances are measured from it); ``cycle`` the index of the cycle (t0 = cycle * period).
    """

    n: int
    period: float
    t0: float
    cycle: int
    tau: Array
    x: Array
    E: Array
    fE: Array
    s: Array
    fs: Array
    origin: Array
    translation_only: bool = False
    atol: float = 1e-4  # the integrator's tolerances: what a net displacement must stand out from
    rtol: float = 1e-4

    # --- the rigid motion of one cycle -----------------------------------------------------------
    @property
    def _pos(self) -> slice:
        return slice(self.n, self.n + 2)

    @property
    def _vel(self) -> slice:
        return slice(2 * self.n + 2, 2 * self.n + 4)

    def _complex_position(self, rows: Array) -> Array:
        return rows[..., self.n] + 1j * rows[..., self.n + 1]

    @cached_property
    def heading_change(self) -> float:
        """beta: the change of the mean link angle over one cycle, rad (0 by construction with a current)."""
        if self.translation_only:
            return 0.0
        return float(self.x[-1, : self.n].mean() - self.x[0, : self.n].mean())

    @cached_property
    def displacement(self) -> complex:
        """The CM's displacement over the stored cycle (x + iy), m."""
        p = self._complex_position(self.x)
        return complex(p[-1] - p[0])

    @cached_property
    def energy_per_cycle(self) -> float:
        """Joint energy over one steady gait cycle, J."""
        return float(self.E[-1] - self.E[0])

    @cached_property
    def forward_per_cycle(self) -> float:
        """Forward distance over one steady gait cycle, m."""
        return float(self.s[-1] - self.s[0])

    @cached_property
    def circle_radius(self) -> float:
        """Radius of the circle the cycle starts lie on; inf for a straight swim."""
        beta = self.heading_change
        if abs(math.sin(beta / 2)) < 1e-12:
            return math.inf
        return abs(self.displacement) / (2 * abs(math.sin(beta / 2)))

    def cycle_starts(self, j: ArrayLike) -> Array:
        """CM positions (complex) at the starts of cycles ``cycle + j`` (j >= 0)."""
        p0 = complex(self._complex_position(self.x[0]))
        beta = self.heading_change
        j = np.asarray(j, float)
        if abs(beta) < 1e-12:
            return p0 + j * self.displacement
        turn = np.exp(1j * beta)
        return p0 + self.displacement * (1 - turn**j) / (1 - turn)

    # --- any later time -----------------------------------------------------------------------------
    def _split(self, t: float) -> tuple[int, float]:
        j = int(math.floor((t - self.t0) / self.period))
        return max(j, 0), t - self.t0 - max(j, 0) * self.period

    def _interval(self, tau: float) -> tuple[int, float, float]:
        k = int(np.searchsorted(self.tau, tau, side="right")) - 1
        k = min(max(k, 0), len(self.tau) - 2)
        h = self.tau[k + 1] - self.tau[k]
        return k, h, (tau - self.tau[k]) / h

    def energy_at(self, t: float) -> float:
        """Energy from the steady cycle's start to time t, in closed form, J."""
        j, tau = self._split(t)
        k, h, s = self._interval(tau)
        within = _hermite(s, h, self.E[k], self.E[k + 1], self.fE[k], self.fE[k + 1]) - self.E[0]
        return float(self.E[0] + j * self.energy_per_cycle + within)

    def forward_at(self, t: float) -> float:
        """Forward distance from the steady cycle's start to time t, in closed form, m."""
        j, tau = self._split(t)
        k, h, s = self._interval(tau)
        within = _hermite(s, h, self.s[k], self.s[k + 1], self.fs[k], self.fs[k + 1]) - self.s[0]
        return float(self.s[0] + j * self.forward_per_cycle + within)

    def state_at(self, t: float) -> Array:
        """The robot's state (eq. 18) at ``t`` >= t0: the stored cycle's, moved by g^j. Angles and the
        position are cubic Hermite in their rates; the rates themselves are linear between samples."""
        j, tau = self._split(t)
        k, h, s = self._interval(tau)
        n = self.n
        a, b = self.x[k], self.x[k + 1]
        x = a + s * (b - a)
        rates = slice(n + 2, 2 * n + 2)
        x[:n] = _hermite(s, h, a[:n], b[:n], a[rates], b[rates])
        x[self._pos] = _hermite(s, h, a[self._pos], b[self._pos], a[self._vel], b[self._vel])
        turn_angle = j * self.heading_change
        p0 = complex(self._complex_position(self.x[0]))
        start = complex(self.cycle_starts(np.array([j]))[0])
        p = start + np.exp(1j * turn_angle) * (complex(x[n], x[n + 1]) - p0)
        v = np.exp(1j * turn_angle) * complex(*x[self._vel])
        x[:n] += turn_angle
        x[self._pos] = (p.real, p.imag)
        x[self._vel] = (v.real, v.imag)
        return x

    # --- the distance -------------------------------------------------------------------------------
    @cached_property
    def relative_path(self) -> Array:
        """CM path within the stored cycle relative to its start (complex)."""
        p = self._complex_position(self.x)
        return p - p[0]

    @cached_property
    def wiggle(self) -> float:
        """The CM's largest excursion from the cycle's start within the cycle, m."""
        return float(np.abs(self.relative_path).max())

    @property
    def moves(self) -> bool:
        """Whether the net displacement per cycle stands out from the integration error (ten times
        the tolerance on the CM's excursion within the cycle): below that, the steady motion's drift
        is the integrator's noise, and no arrival time can be read from it."""
        return abs(self.displacement) > 10 * (self.atol + self.rtol * self.wiggle)

    def arrival(self, distance: float) -> tuple[float | None, str]:
        """(the first t >= t0 with |p(t) - origin| >= distance, '') or (None, why it never comes)."""
        if not self.moves:
            return None, (f"no net progress in the steady state ({abs(self.displacement):.2g} m per cycle, "
                          "within the integration error)")
        hit = self.first_time_at_distance(distance)
        if hit is None:
            return None, (f"circles inside {self.reachable():.4g} m of the start "
                          f"(circle radius {self.circle_radius:.4g} m)")
        return hit, ""

    def never_arrives(self, distance: float) -> str | None:
        """Why the steady motion never gets ``distance`` from the start, or None when it does."""
        return self.arrival(distance)[1] or None

    def reachable(self) -> float:
        """An upper bound of |p - origin| over the whole extrapolated motion (inf for a straight swim
        that moves)."""
        radius, wiggle = self.circle_radius, self.wiggle
        origin = complex(*self.origin)
        if math.isinf(radius):
            return math.inf if abs(self.displacement) > 0 else abs(complex(self.cycle_starts([0])[0]) - origin) + wiggle
        p0 = complex(self._complex_position(self.x[0]))
        centre = p0 + self.displacement / (1 - np.exp(1j * self.heading_change))
        return abs(centre - origin) + radius + wiggle

    def first_time_at_distance(self, distance: float) -> float | None:
        """The first t >= t0 with |p(t) - origin| >= distance, or None when the steady motion never gets
        that far (a swim circling inside a smaller radius, or one that does not move)."""
        if not self.moves or self.reachable() < distance:
            return None
        origin = complex(*self.origin)
        path, wiggle = self.relative_path, self.wiggle
        beta = self.heading_change
        span = MAX_CYCLES if abs(beta) < 1e-12 else min(MAX_CYCLES, int(2 * math.pi / abs(beta)) + 2)
        first, size = self._first_candidate(distance - wiggle, span), FIRST_BATCH
        while first < span:
            j = np.arange(first, min(first + size, span))
            starts = self.cycle_starts(j)
            near = np.flatnonzero(np.abs(starts - origin) + wiggle >= distance)
            for i in near:  # the first one with a sample beyond the distance, in order
                moved = starts[i] + np.exp(1j * j[i] * beta) * path
                beyond = np.flatnonzero(np.abs(moved - origin) >= distance)
                if beyond.size:
                    return self._locate(int(j[i]), int(beyond[0]), distance)
            first, size = first + size, 2 * size
        return None

    def _first_candidate(self, radius: float, span: int) -> int:
        """A cycle no later than the first whose start is ``radius`` from the origin (straight swims:
        solved in closed form, so a slow swimmer's thousands of cycles are not stepped through)."""
        if abs(self.heading_change) >= 1e-12 or radius <= 0:
            return 0
        start = complex(self.cycle_starts([0])[0]) - complex(*self.origin)
        step = self.displacement
        # |start + j step| = radius: the larger root of |step|^2 j^2 + 2 Re(start conj(step)) j + |start|^2 - r^2
        a, b, c = abs(step) ** 2, 2 * (start * step.conjugate()).real, abs(start) ** 2 - radius**2
        disc = b * b - 4 * a * c
        if a == 0 or disc < 0:
            return 0
        return int(min(max(0.0, (-b + math.sqrt(disc)) / (2 * a) - 2), span))

    def _locate(self, j: int, k: int, distance: float) -> float:
        """Bisection on the Hermite path between samples k - 1 and k of cycle j (as the integrator does
        between its steps)."""
        base = self.t0 + j * self.period
        if k == 0:
            return base
        lo, hi = self.tau[k - 1], self.tau[k]
        origin = self.origin
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            p = self.state_at(base + mid)[self._pos]
            if math.hypot(p[0] - origin[0], p[1] - origin[1]) >= distance:
                hi = mid
            else:
                lo = mid
        return base + hi
