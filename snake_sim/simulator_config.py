"""The simulator's parameters (SI, the names of its ROS parameters) and their validation, without ROS.

The node declares one ROS parameter per field, with the field's default, and builds its
:class:`~snake_sim.session.SimulationSession` through :meth:`SimulatorConfig.session`, which
raises ValueError naming the first impossible value.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

from . import defaults
from .fixed_step import COMMAND_MODES, INTEGRATORS, FixedStepIntegrator
from .model import SnakeModel
from .params import ParameterError, float_list, load_preset
from .session import MODES, Event, SimulationSession

# What may change while the simulator runs; the rest defines the robot, its state or its clock.
RUNTIME_PARAMETERS = ("stop_distance", "command_timeout", "stall_error_after", "publish_decimation",
                      "clock_decimation", "marker_decimation")


@dataclass(frozen=True)
class SimulatorConfig:
    preset: str = defaults.PRESET
    n: int = defaults.N_LINKS
    current: Sequence[float] = defaults.CURRENT  # m/s
    initial_pose: Sequence[float] = (0.0, 0.0, 0.0)  # x, y, heading
    initial_joint_positions: Sequence[float] = ()  # rad; empty: all zero
    initial_joint_velocities: Sequence[float] = ()  # rad/s; empty: all zero
    integrator: str = "rosenbrock"  # rosenbrock | rk4 | stable_pd
    substeps: int = 0  # 0: automatic (rosenbrock: 3 per ms; rk4: from the closed loop's stiffness)
    control_period: float = defaults.CONTROL_PERIOD  # s
    mode: str = "lockstep"  # lockstep | realtime
    command_mode: str = "impedance"  # impedance | effort
    publish_decimation: int = defaults.TOPIC_DECIMATION  # pose, odometry, links, markers: every k-th period
    clock_decimation: int = defaults.CLOCK_DECIMATION  # /clock: every k-th period (and at each resend)
    marker_decimation: int = defaults.MARKER_DECIMATION  # /snake/markers: with every k-th pose
    command_timeout: float = 1.0  # s without a command before lockstep warns
    stall_error_after: float = 10.0  # s without a command before lockstep reports an ERROR (stalled)
    default_kp: float = defaults.KP  # servo gains until /joint_command/gains says otherwise
    default_kd: float = defaults.KD
    stop_distance: float = 0.0  # m; 0: never stop
    start_paused: bool = False

    def changed(self, changes: dict) -> SimulatorConfig:
        """This configuration with runtime ``changes`` applied; ValueError naming the first one refused."""
        ours = {f.name for f in fields(self)}
        for name in changes:
            if name in ours and name not in RUNTIME_PARAMETERS:
                raise ValueError(f"{name} cannot change while the simulator runs (it defines the robot, its "
                                 f"state or its clock): restart the simulator; at runtime only "
                                 f"{', '.join(RUNTIME_PARAMETERS)} can change")
        new = replace(self, **{k: v for k, v in changes.items() if k in ours})
        if not (math.isfinite(new.stop_distance) and new.stop_distance >= 0):
            raise ValueError(f"stop_distance must be >= 0 m, got {new.stop_distance}")
        if not (math.isfinite(new.stall_error_after) and 0 < new.command_timeout <= new.stall_error_after):
            raise ValueError(f"need 0 < command_timeout <= stall_error_after, got {new.command_timeout}, "
                             f"{new.stall_error_after}")
        for name in ("publish_decimation", "clock_decimation", "marker_decimation"):
            if getattr(new, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(new, name)}")
        return new

    def session(self, listener: Callable[[Event], None] | None = None,
                clock: Callable[[], float] = time.monotonic) -> SimulationSession:
        """The session these parameters describe; ValueError if any is impossible."""
        try:
            robot = load_preset(self.preset, n=self.n, current=tuple(finite_floats(self.current, "current")))
        except (ParameterError, ValueError) as exc:
            raise ValueError(f"invalid robot parameters: {exc}") from None
        for name, value, choices in (("mode", self.mode, MODES), ("command_mode", self.command_mode, COMMAND_MODES),
                                     ("integrator", self.integrator, INTEGRATORS)):
            if value not in choices:
                raise ValueError(f"{name} must be one of {choices}, got {value!r}")
        if not (self.control_period > 0 and math.isfinite(self.control_period)):
            raise ValueError(f"control_period must be > 0 s, got {self.control_period}")
        if (self.substeps < 0 or min(self.publish_decimation, self.clock_decimation, self.marker_decimation) < 1
                or not self.command_timeout > 0):
            raise ValueError("substeps must be >= 0 (0 = auto), publish_decimation, clock_decimation and "
                             "marker_decimation >= 1, command_timeout > 0")
        pose = finite_floats(self.initial_pose, "initial_pose")
        if len(pose) != 3:
            raise ValueError(f"initial_pose must be [x, y, yaw], got {pose}")
        joints = robot.n - 1
        phi0, phid0 = (np.zeros(joints) if len(v) == 0 else np.asarray(v, float)
                       for v in (self.initial_joint_positions, self.initial_joint_velocities))
        for name, arr in (("initial_joint_positions", phi0), ("initial_joint_velocities", phid0)):
            if arr.shape != (joints,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be {joints} finite values, got {arr.tolist()}")
        if not (self.default_kp > 0 and self.default_kd > 0):
            raise ValueError("default_kp and default_kd must be > 0")
        model = SnakeModel(robot)
        integrator = FixedStepIntegrator(model, integrator=self.integrator, mode=self.command_mode,
                                         substeps="auto" if self.substeps == 0 else int(self.substeps))
        x0 = model.state_from_joints(phi0, phid0, heading=pose[2], p=(pose[0], pose[1]))
        integrator.warm_up(x0, self.control_period)
        return SimulationSession(
            model, integrator, x0, int(round(self.control_period * 1e9)), mode=self.mode,
            kp=np.full(joints, float(self.default_kp)), kd=np.full(joints, float(self.default_kd)),
            stop_distance=float(self.stop_distance), start_paused=bool(self.start_paused),
            command_timeout=float(self.command_timeout), stall_error_after=float(self.stall_error_after),
            listener=listener, clock=clock)


def finite_floats(value, name: str) -> list[float]:
    """A parameter that must be a list of finite numbers (a scalar counts as a list of one)."""
    out = float_list(value, name)
    return out if isinstance(out, list) else [out]
