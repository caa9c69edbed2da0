"""A path-following swim without ROS: the simulator's own stepping session (the one the nodes run),
the gait + PD controller with the heading controller's joint offset, and LOS / integral-LOS guidance
updated at the odometry rate, as the guidance node sees it.

Metrics along the path: time, energy (the joint work the integrator applied, eq. 22), energy per
metre of path, COT along the path (eq. 24 with the path's length), the cross-track error over time,
its final value and its RMS after settling (snake_energy.monitor.GuidanceTrack, as the monitor),
waypoints reached, and how the swim ended.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from snake_control.controller import GaitController
from snake_control.guidance import GuidanceState, PathFollower, PathSpec
from snake_control.offset_schedule import OffsetSchedule
from snake_energy.experiments.swim import SwimError
from snake_energy.metrics import GRAVITY
from snake_energy.monitor import GuidanceTrack
from snake_sim import defaults
from snake_sim.engine.session import Event
from snake_sim.engine.simulator_config import SimulatorConfig


@dataclass
class PathSwimResult:
    """A path swim's guidance track, energy and how it ended."""
    t: np.ndarray  # guidance times, s
    position: np.ndarray  # CM (len(t), 2), m
    cross_track: np.ndarray  # m
    heading: np.ndarray  # theta_bar, rad
    heading_reference: np.ndarray  # rad
    offset: np.ndarray  # phi_0, rad
    segment: np.ndarray  # active segment
    energy: float  # J
    time: float  # s
    ended: str  # "path complete" | "t_max"
    waypoints_reached: int
    path_length: float  # m
    total_mass: float  # kg
    final: GuidanceState = field(default_factory=GuidanceState)

    @property
    def reached(self) -> bool:
        """Whether the path was completed."""
        return self.ended == "path complete"

    @property
    def cross_track_final(self) -> float:
        """The cross-track error at the end, m."""
        return float(self.cross_track[-1])

    @cached_property
    def _track(self) -> GuidanceTrack:
        """The cross-track statistics as the energy monitor and the bag analysis compute them."""
        track = GuidanceTrack()
        for t, y in zip(self.t, self.cross_track, strict=True):
            track.add(float(t), {"cross_track_error": float(y)})
        return track

    @property
    def settled_at(self) -> float | None:
        """The first time the cross-track error is within GuidanceTrack.SETTLED of zero, s (None: never)."""
        return self._track.settled_at

    @property
    def cross_track_rms(self) -> float:
        """RMS of the cross-track error from :attr:`settled_at` on (NaN if it never settled)."""
        return self._track.summary()["cross_track_rms"]

    @property
    def energy_per_meter(self) -> float:
        """Joint energy per metre of path, J/m."""
        return self.energy / self.path_length

    @property
    def cot_path(self) -> float:
        """COT along the path: E / (m g L_path) (eq. 24 with the path's length)."""
        return self.energy / (self.total_mass * GRAVITY * self.path_length)

    def metrics(self) -> dict:
        """The swim's figures as one dict."""
        return {"ended": self.ended, "reached": self.reached, "time": self.time, "energy": self.energy,
                "path_length": self.path_length, "waypoints_reached": self.waypoints_reached,
                "cross_track_final": self.cross_track_final, "cross_track_rms": self.cross_track_rms,
                "settled_at": self.settled_at, "energy_per_meter": self.energy_per_meter,
                "cot_path": self.cot_path, "max_offset_deg": math.degrees(float(np.max(np.abs(self.offset))))}


def path_swim(controller: GaitController, path: PathSpec, preset: str = defaults.PRESET, n: int | None = None,
              current: tuple[float, float] = (0.0, 0.0), initial_pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
              t_max: float = 300.0, control_period: float = defaults.CONTROL_PERIOD,
              guidance_decimation: int = defaults.TOPIC_DECIMATION) -> PathSwimResult:
    """Swim ``path`` from ``initial_pose`` (x, y in m, heading in rad) until its last waypoint or t_max.

    The guidance sees the state every ``guidance_decimation`` periods (the odometry rate) and its joint
    offset takes effect from the next state (:class:`~snake_control.offset_schedule.OffsetSchedule`, the
    controller node's own schedule): through the nodes in lockstep the controller waits
    for the stamped answer to each odometry and applies it from the next state (joint_offset_sync_period),
    which is this schedule, so the nodes give this swim to rounding."""
    if not (t_max > 0 and math.isfinite(t_max)):
        raise ValueError(f"t_max must be a positive number, got {t_max}")
    if guidance_decimation < 1:
        raise ValueError(f"guidance_decimation must be >= 1, got {guidance_decimation}")
    phi0, phid0 = controller.initial_joint_state()
    config = SimulatorConfig(preset=preset, n=controller.gait.n if n is None else n, current=tuple(current),
                             initial_pose=tuple(initial_pose), initial_joint_positions=tuple(phi0),
                             initial_joint_velocities=tuple(phid0), control_period=control_period)
    session = config.session()
    model = session.model
    if model.n != controller.gait.n:
        raise ValueError(f"the gait is for n = {controller.gait.n} but the robot has n = {model.n}")
    lay = model.layout
    follower = PathFollower(path)
    rows: list[tuple] = []
    # The controller node's schedule: each odometry's answer acts from the next state.
    offsets = OffsetSchedule(sync_period=guidance_decimation * control_period)
    steps = int(math.ceil(t_max / control_period))
    ended = "t_max"
    for k in range(steps + 1):
        if k % guidance_decimation == 0:  # the odometry rate: what a guidance node would see
            x = session.x
            state = follower.update(session.t, x[lay.position], float(x[lay.theta].mean()))
            offsets.answer(session.t, state.offset)
            rows.append((session.t, *x[lay.position], state.cross_track, state.heading, state.heading_reference,
                         state.offset, state.segment))
            if state.complete:
                ended = "path complete"
                break
        if k == steps:
            break
        offset = offsets.advance(session.t)
        command = controller.command(session.t, *session.joints(), joint_offset=offset)
        if session.step(command) is Event.FAILED:
            raise SwimError(f"the simulation diverged at t = {session.t:.3f} s: {session.failed}")
    data = np.array(rows)
    return PathSwimResult(t=data[:, 0], position=data[:, 1:3], cross_track=data[:, 3], heading=data[:, 4],
                          heading_reference=data[:, 5], offset=data[:, 6], segment=data[:, 7].astype(int),
                          energy=float(session.applied_work), time=float(session.t), ended=ended,
                          waypoints_reached=follower.state.waypoints_reached, path_length=path.length,
                          total_mass=model.params.total_mass, final=follower.state)
