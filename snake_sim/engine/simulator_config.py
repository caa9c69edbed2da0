"""The simulator's parameters (SI, the names of its ROS parameters) and their validation, without ROS.

The node declares one ROS parameter per field, with the field's default, and builds its
:class:`~snake_sim.engine.session.SimulationSession` through :meth:`SimulatorConfig.session`, which
raises ValueError naming the first impossible value.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields, replace

import numpy as np

from snake_sim import defaults
from snake_sim.engine.bus import Bus
from snake_sim.engine.imperfections import DelayLine, Imperfections, StateChannel
from snake_sim.engine.rules import SessionRules
from snake_sim.engine.session import Event, SimulationSession
from snake_sim.node_params import check_ranges, param, runtime_names, same_as
from snake_sim.physics.fixed_step import FixedStepIntegrator
from snake_sim.physics.methods import COMMAND_MODES, INTEGRATORS, MAX_SUBSTEPS
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import ParameterError, float_list, load_preset
from snake_sim.ros.topic_commands import COMMAND_INTERFACES

HARDWARE_INTERFACES = ("native", "topic_based")


@dataclass(frozen=True)
class SimulatorConfig:
    """The simulator node's parameters; each field is one ROS parameter."""
    preset: str = param(defaults.PRESET, "robot preset: a name in config/robots or a path to a robot YAML file")
    n: int = param(defaults.N_LINKS, "number of links", low=2, high=defaults.MAX_LINKS)
    current: Sequence[float] = param(defaults.CURRENT, "constant ocean current [V_x, V_y], inertial frame", "m/s")
    initial_pose: Sequence[float] = param((0.0, 0.0, 0.0), "start pose [x, y, heading] of the CM", "m, m, rad")
    initial_joint_positions: Sequence[float] = param((), "phi at t = 0, one per joint; empty: all zero", "rad")
    initial_joint_velocities: Sequence[float] = param((), "phid at t = 0, one per joint; empty: all zero", "rad/s")
    integrator: str = param("rosenbrock", "fixed-step method per control period", choices=INTEGRATORS)
    substeps: int = param(0, "internal steps per control period; 0: automatic (rosenbrock 3 per ms, rk4 from "
                          "the closed loop's stiffness)", low=0, high=MAX_SUBSTEPS)
    control_period: float = param(defaults.CONTROL_PERIOD, "control period: one state out, one command in", "s",
                                  low=0, low_open=True, high=1.0)
    mode: str = same_as(SessionRules, "mode")
    command_mode: str = param("impedance", "impedance: the joint servo runs its PD law at every internal step; "
                              "effort: the torque is held over the period", choices=COMMAND_MODES)
    publish_decimation: int = param(defaults.TOPIC_DECIMATION, "pose, odometry, links, applied work: every k-th "
                                    "period", low=1, runtime=True)
    clock_decimation: int = param(defaults.CLOCK_DECIMATION, "/clock: every k-th period (and at each resend)",
                                  low=1, runtime=True)
    marker_decimation: int = param(defaults.MARKER_DECIMATION, "/snake/markers: with every k-th pose", low=1,
                                   runtime=True)
    command_timeout: float = same_as(SessionRules, "command_timeout")
    command_timeout_action: str = same_as(SessionRules, "timeout_action")
    stall_error_after: float = same_as(SessionRules, "stall_error_after")
    default_kp: float = param(defaults.KP, "servo stiffness until /joint_command/gains says otherwise", "N m/rad",
                              low=0, low_open=True)
    default_kd: float = param(defaults.KD, "servo damping until /joint_command/gains says otherwise", "N m s/rad",
                              low=0, low_open=True)
    stop_distance: float = same_as(SessionRules, "stop_distance")
    hardware_interface: str = param("native", "native: /joint_command from the controller node; topic_based: "
                                    "ros2_control's topic-based hardware interface (docs/hil.md)",
                                    choices=HARDWARE_INTERFACES)
    joint_commands_topic: str = param("/robot_joint_commands", "topic_based: JointState commands by joint name "
                                      "(position, velocity or effort)")
    joint_states_topic: str = param("/robot_joint_states", "topic_based: JointState states (position, velocity, "
                                    "effort) every period")
    joint_command_interface: str = param("position", "topic_based: the command interface the URDF's ros2_control "
                                         "block declares for every joint", choices=COMMAND_INTERFACES)
    velocity_gain: float = param(defaults.KD, "topic_based: the joint module's velocity loop gain kv for velocity "
                                 "commands", "N m s/rad", low=0, low_open=True)
    encoder_resolution: float = same_as(Imperfections, "encoder_resolution")
    angle_noise: float = same_as(Imperfections, "angle_noise")
    rate_noise: float = same_as(Imperfections, "rate_noise")
    state_latency: int = same_as(Imperfections, "state_latency")
    state_jitter: int = same_as(Imperfections, "state_jitter")
    state_loss: float = same_as(Imperfections, "state_loss")
    command_latency: int = same_as(Imperfections, "command_latency")
    command_jitter: int = same_as(Imperfections, "command_jitter")
    command_loss: float = same_as(Imperfections, "command_loss")
    actuator_lag: float = param(0.0, "imperfection: time constant of the motors' first-order lag behind the "
                                "servo's demand; 0: none (rosenbrock only)", "s", low=0, high=1.0)
    imperfection_seed: int = same_as(Imperfections, "seed")
    start_paused: bool = same_as(SessionRules, "start_paused")
    allow_reset: bool = param(True, "answer ~/reset; swim turns it off, since a swim's energy and distance come "
                              "from one run", runtime=True)

    def imperfections(self) -> Imperfections:
        """The real-world imperfections these parameters turn on (ValueError for an impossible one)."""
        return Imperfections(
            encoder_resolution=float(self.encoder_resolution), angle_noise=float(self.angle_noise),
            rate_noise=float(self.rate_noise), state_latency=self.state_latency, state_jitter=self.state_jitter,
            state_loss=float(self.state_loss), command_latency=self.command_latency,
            command_jitter=self.command_jitter, command_loss=float(self.command_loss), seed=self.imperfection_seed)

    def changed(self, changes: dict) -> SimulatorConfig:
        """This configuration with runtime ``changes`` applied; ValueError naming the first one refused."""
        ours = {f.name for f in fields(self)}
        for name in changes:
            if name in ours and name not in RUNTIME_PARAMETERS:
                raise ValueError(f"{name} cannot change while the simulator runs (it defines the robot, its "
                                 f"state or its clock): restart the simulator; at runtime only "
                                 f"{', '.join(RUNTIME_PARAMETERS)} can change")
        new = replace(self, **{k: v for k, v in changes.items() if k in ours})
        new.check()
        return new

    def check(self) -> None:
        """ValueError naming the first impossible value: each field against its declaration, then the
        rules that tie fields together (the only ones written here)."""
        check_ranges(self)
        self.rules()  # the session's own rule: command_timeout <= stall_error_after
        if self.hardware_interface == "topic_based" and self.command_mode != "impedance":
            raise ValueError("hardware_interface topic_based needs command_mode impedance: position and velocity "
                             "commands run through the joint servo inside each period")
        for name in ("joint_commands_topic", "joint_states_topic"):
            topic = getattr(self, name)
            if not topic.startswith("/") or topic.rstrip("/") != topic or " " in topic:
                raise ValueError(f"{name} must be an absolute topic name such as /robot_joint_states, got {topic!r}")
        if self.joint_commands_topic == self.joint_states_topic:
            raise ValueError("joint_commands_topic and joint_states_topic must differ")

    def session(self, listener: Callable[[Event], None] | None = None,
                clock: Callable[[], float] = time.monotonic) -> SimulationSession:
        """The session these parameters describe; ValueError if any is impossible."""
        self.check()
        current = finite_floats(self.current, "current")
        if len(current) != 2:
            raise ValueError(f"current must be [V_x, V_y], got {current}")
        try:
            robot = load_preset(self.preset, n=self.n, current=(current[0], current[1]))
        except (ParameterError, ValueError) as exc:
            raise ValueError(f"invalid robot parameters: {exc}") from None
        pose = finite_floats(self.initial_pose, "initial_pose")
        if len(pose) != 3:
            raise ValueError(f"initial_pose must be [x, y, yaw], got {pose}")
        joints = robot.n - 1
        phi0, phid0 = (np.zeros(joints) if len(v) == 0 else np.asarray(v, float)
                       for v in (self.initial_joint_positions, self.initial_joint_velocities))
        for name, arr in (("initial_joint_positions", phi0), ("initial_joint_velocities", phid0)):
            if arr.shape != (joints,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be {joints} finite values, got {arr.tolist()}")
        model = SnakeModel(robot)
        integrator = FixedStepIntegrator(model, integrator=self.integrator, mode=self.command_mode,
                                         substeps="auto" if self.substeps == 0 else int(self.substeps),
                                         actuator_lag=float(self.actuator_lag))
        x0 = model.state_from_joints(phi0, phid0, heading=pose[2], p=(pose[0], pose[1]))
        if self.hardware_interface == "topic_based":  # the velocity loop's gain sets a period's cost as kd does
            try:
                integrator.substep_count(x0, self.control_period, np.full(joints, float(self.velocity_gain)))
            except ValueError as exc:
                raise ValueError(f"velocity_gain {self.velocity_gain:g}: {exc}") from None
        integrator.warm_up(x0, self.control_period)
        imperfections = self.imperfections()
        state_rng, command_rng = imperfections.generators()
        sensors = StateChannel(imperfections, state_rng) if imperfections.active else None
        command_delay = None
        if imperfections.commands_delayed:
            command_delay = DelayLine(imperfections.command_latency, imperfections.command_jitter,
                                      imperfections.command_loss, command_rng)
        return SimulationSession(
            model, integrator, x0, int(round(self.control_period * 1e9)), self.rules(),
            Bus(sensors, command_delay, lockstep=self.mode == "lockstep"), listener=listener, clock=clock,
            kp=np.full(joints, float(self.default_kp)), kd=np.full(joints, float(self.default_kd)))

    def rules(self) -> SessionRules:
        """The session's rules these parameters give (ValueError naming an impossible one)."""
        return SessionRules(mode=self.mode, stop_distance=float(self.stop_distance),
                            start_paused=bool(self.start_paused), command_timeout=float(self.command_timeout),
                            stall_error_after=float(self.stall_error_after),
                            timeout_action=self.command_timeout_action)


def finite_floats(value, name: str) -> list[float]:
    """A parameter that must be a list of finite numbers (a scalar counts as a list of one)."""
    out = float_list(value, name)
    return out if isinstance(out, list) else [out]


# What may change while the simulator runs; the rest defines the robot, its state or its clock.
RUNTIME_PARAMETERS = runtime_names(SimulatorConfig)
