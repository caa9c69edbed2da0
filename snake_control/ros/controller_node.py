"""``controller`` node: answers each /joint_states with the eq. (20) torque and its references.

/joint_command carries the references (position, velocity) and the torque (effort) of every period;
/snake/joint_reference repeats the references every ``reference_decimation``-th state, for watching.
/snake/joint_offset (std_msgs/Float64, rad) adds a joint offset phi_0 to every reference on top of
gamma: the heading controller's output (the guidance node, or a user's own), applied phase-continuously:
the offset in force moves towards the latest one by at most ``joint_offset_rate`` rad/s of the state
stamps, so phi* never jumps. Offsets that are not finite or beyond +-MAX_JOINT_OFFSET are rejected
with a log line. /snake/joint_offset_stamped (sensor_msgs/JointState, one entry "joint_offset") is the
same offset stamped with the odometry it answers: with ``joint_offset_sync_period`` (s, the odometry
period; lockstep only, 0 = off) the controller holds its answer to each state until the guidance has
answered the last odometry before it, and applies each offset from the first state after that
odometry, so a swim through the nodes does not depend on delivery timing (snake_energy.experiments.path_swim is
the same schedule). An answer missing for ``joint_offset_wait`` s of wall time switches that off, with
an error in the log, rather than stalling the swim.

Parameters are SI (rad, rad/s). Runtime changes are validated and applied phase-continuously.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64, Float64MultiArray

from snake_control.controller import GaitController
from snake_control.controller_config import GAIT_KEYS, ControllerConfig
from snake_control.gait import GaitError, gait_from_parameters
from snake_control.offset_schedule import OffsetSchedule
from snake_control.pd import ControllerError, JointPD
from snake_sim import stamps, topics
from snake_sim.node_params import check_ranges
from snake_sim.robot.params import float_list
from snake_sim.ros import cdr
from snake_sim.ros import interface as ros
from snake_sim.ros.in_process import Trampoline

MAX_JOINT_OFFSET = math.radians(45.0)  # rad: a larger offset is no steering command


SUMMARY = ("The gait + PD joint controller: answers each /joint_states with the eq. (20) torque and its "
           "references on /joint_command, steered by /snake/joint_offset(_stamped).")


class ControllerNode(Node):
    """The controller: a joint command for every joint state, with runtime-changeable gait and gains."""
    def __init__(self, **kwargs) -> None:
        super().__init__("controller", **kwargs)
        config = ControllerConfig(**ros.declare_fields(self, ControllerConfig))
        check_ranges(config)
        self.n = config.n
        self.values = config.gait_values()
        self.reference_decimation = config.reference_decimation
        self.states_answered = 0
        self.controller = self.build(self.values)  # raises ValueError on impossible parameters
        self.phase_offset = 0.0  # phase = omega t + offset; moves when omega changes so phi* never jumps
        self.last_t = 0.0
        self.names = ros.joint_names(self.n)
        # States come in and commands go out as CDR bytes: rclpy's conversion to and from message
        # objects was half the cost of each message (snake_sim.ros.cdr).
        joints = self.n - 1
        self.state_decoder = cdr.JointStateDecoder(self.names)
        self.command_encoder = cdr.JointStateEncoder(self.names, joints, joints, joints)
        self.reference_encoder = cdr.JointStateEncoder(self.names, joints, joints, 0)
        self.rejected = 0
        self.pub_cmd = self.create_publisher(JointState, topics.JOINT_COMMAND, ros.QOS_STREAM)
        self.pub_gains = self.create_publisher(Float64MultiArray, topics.GAINS, ros.QOS_LATCHED)
        self.pub_ref = self.create_publisher(JointState, topics.REFERENCE, ros.QOS_STREAM)
        self.sub_state = self.create_subscription(JointState, topics.JOINT_STATES, self.on_state, ros.QOS_STREAM,
                                                  raw=True)
        # Composed with the simulator (snake_sim.ros.in_process): where each command goes in the process, as data.
        self.hand_command: Callable | None = None
        self.trampoline: Trampoline | None = None
        self.offsets = OffsetSchedule(config.joint_offset_sync_period, config.joint_offset_rate)
        self.sync_wait = config.joint_offset_wait
        # The offsets' first publisher is locked in: a stray one is refused (and logged as an ERROR).
        self.inputs = ros.TrustedInputs(self)
        self.inputs.subscribe(Float64, topics.JOINT_OFFSET, self.on_joint_offset, ros.QOS_DEEP)
        self.held: cdr.JointStateData | None = None  # the state waiting for its offset
        self.held_since = 0.0
        self.newest_state = 0.0  # s: the latest state stamp seen, held or answered
        self.inputs.subscribe(JointState, topics.JOINT_OFFSET_STAMPED, self.on_joint_offset_stamped, ros.QOS_DEEP)
        self.create_timer(1.0, self.inputs.problems)
        if self.offsets.synchronised:
            self.create_timer(0.05, self.check_held)
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.publish_gains()
        g = self.controller.gait
        self.get_logger().info(f"controller: {config.gait}, alpha = {math.degrees(g.alpha):g} deg, omega = "
                               f"{math.degrees(g.omega):g} deg/s, delta = {math.degrees(g.delta):g} deg")

    def build(self, v: dict) -> GaitController:
        """The controller the parameter values ``v`` describe; ControllerError naming an impossible one."""
        try:
            gait = gait_from_parameters(self.n, v)
            pd = JointPD.create(self.n - 1, float_list(v["kp"], "kp"), float_list(v["kd"], "kd"),
                                v["feedforward"])
            return GaitController(gait, pd)
        except (GaitError, ControllerError, ValueError, TypeError) as exc:
            raise ValueError(str(exc)) from None

    def on_set_parameters(self, params) -> SetParametersResult:
        """A runtime parameter change: the new gait and gains, phase-continuous, or a refusal with its reason."""
        new = dict(self.values)
        for p in params:
            if p.name in GAIT_KEYS:
                new[p.name] = p.value
        try:
            check_ranges(replace(ControllerConfig(n=self.n), **new))
            controller = self.build(new)
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        old = self.controller.gait
        # Keep omega t + offset continuous at the last state's time.
        self.phase_offset = old.omega * self.last_t + self.phase_offset - controller.gait.omega * self.last_t
        gains_changed = not (np.array_equal(controller.pd.kp, self.controller.pd.kp)
                             and np.array_equal(controller.pd.kd, self.controller.pd.kd))
        self.controller, self.values = controller, new
        if gains_changed:
            self.publish_gains()
        return SetParametersResult(successful=True)

    def publish_gains(self) -> None:
        """Publish the PD gains (latched) so the simulator's joint servos use the same."""
        pd = self.controller.pd
        self.pub_gains.publish(Float64MultiArray(data=np.concatenate([pd.kp, pd.kd]).tolist()))

    def valid_offset(self, value: float) -> bool:
        """Whether a joint offset is finite and within MAX_JOINT_OFFSET (counted and logged when not)."""
        if math.isfinite(value) and abs(value) <= MAX_JOINT_OFFSET:
            return True
        self.rejected += 1
        self.get_logger().warn(f"rejected joint offset {value!r} rad: needs a finite value within "
                               f"+-{MAX_JOINT_OFFSET:.3f} rad", throttle_duration_sec=1.0)
        return False

    def on_joint_offset(self, msg: Float64) -> None:
        """An unstamped joint offset from the guidance, applied as it arrives."""
        if self.offsets.synchronised:
            return  # the stamped copy of the same offset is applied on its schedule
        value = float(msg.data)
        self.offsets.receive(value if self.valid_offset(value) else None)

    def on_joint_offset_stamped(self, msg: JointState) -> None:
        """A stamped joint offset: applied on the odometry schedule it was computed for."""
        if list(msg.name) != [topics.JOINT_OFFSET_NAME] or len(msg.position) != 1:
            self.rejected += 1
            self.get_logger().warn(f"rejected stamped joint offset: needs name [{topics.JOINT_OFFSET_NAME!r}] and "
                                   "one position", throttle_duration_sec=1.0)
            return
        value, stamp = float(msg.position[0]), stamps.stamp_seconds(msg.header.stamp)
        if not self.offsets.plausible(stamp, self.newest_state):
            self.rejected += 1
            self.get_logger().warn(f"rejected stamped joint offset: stamped t = {stamp:.9g} s, after the newest state "
                                   f"(t = {self.newest_state:.3f} s) and its odometry", throttle_duration_sec=1.0)
            return
        # A rejected value still answers its odometry.
        self.offsets.answer(stamp, value if self.valid_offset(value) else None)
        if self.held is not None and self.offsets.ready(stamps.stamp_seconds(self.held.stamp_ns)):
            held, self.held = self.held, None
            self.answer(held)

    def check_held(self) -> None:
        """Answer a state held for its joint offset once the wait has run out (with an error)."""
        if self.held is None or time.monotonic() - self.held_since < self.sync_wait:
            return
        t = stamps.stamp_seconds(self.held.stamp_ns)
        self.get_logger().error(f"no stamped joint offset for the state at t = {t:.3f} s within {self.sync_wait:g} s: "
                                "applying joint offsets as they arrive from now on")
        self.offsets.stop_waiting()
        held, self.held = self.held, None
        self.answer(held)

    def on_state(self, data: bytes) -> None:
        """A /joint_states (sensor_msgs/JointState as CDR bytes)."""
        try:
            msg = self.state_decoder(data)
            phi, phid = ros.joint_arrays(msg, self.names, ("position", "velocity"))
        except (cdr.CdrError, ros.MessageRejected) as exc:
            self.reject_state(exc)
            return
        self.take_state(cdr.JointStateData(msg.stamp_ns, msg.frame_id, msg.name, phi, phid, msg.effort))

    def connect_in_process(self, hand_command: Callable, trampoline: Trampoline) -> None:
        """Composed: take states from :meth:`take_state` only (no /joint_states subscription) and hand every
        command to ``hand_command(stamp_ns, position, velocity, effort)`` through ``trampoline``
        (snake_sim.ros.in_process); /joint_command stays published for everyone else."""
        self.destroy_subscription(self.sub_state)
        self.hand_command, self.trampoline = hand_command, trampoline

    def take_state(self, msg: cdr.JointStateData) -> None:
        """A joint state with full, finite position and velocity arrays: from /joint_states (checked), or
        handed over in the process (composed: the simulator's own)."""
        self.newest_state = max(self.newest_state, stamps.stamp_seconds(msg.stamp_ns))
        if not self.offsets.ready(stamps.stamp_seconds(msg.stamp_ns)):
            if self.held is None:
                self.held_since = time.monotonic()
            self.held = msg  # lockstep: one state at a time (a resent state replaces itself)
            return
        self.answer(msg)

    def reject_state(self, reason: Exception) -> None:
        """Count and log a joint state that cannot be answered."""
        self.rejected += 1
        self.get_logger().warn(f"rejected joint state: {reason} ({self.rejected} so far)", throttle_duration_sec=1.0)

    def answer(self, msg: cdr.JointStateData) -> None:
        """The command answering joint state ``msg``: published, and handed over in a composed process."""
        phi, phid = msg.position, msg.velocity
        t = stamps.stamp_seconds(msg.stamp_ns)
        joint_offset = self.offsets.advance(t)
        self.last_t = t
        cmd = self.controller.command(t, phi, phid, phase_offset=self.phase_offset, joint_offset=joint_offset)
        command = self.command_encoder.encode(msg.stamp_ns, cmd.position, cmd.velocity, cmd.effort)
        self.pub_cmd.publish(command)
        if self.hand_command is not None and self.trampoline is not None:
            self.trampoline.post(self.hand_command, msg.stamp_ns, cmd.position, cmd.velocity, cmd.effort)
        self.states_answered += 1
        if (self.states_answered - 1) % self.reference_decimation == 0:
            # The command carries the same references every period; this topic is for watching.
            self.pub_ref.publish(self.reference_encoder.encode(msg.stamp_ns, cmd.position, cmd.velocity))


def main(args=None) -> None:
    """``controller``: the node, or its --help."""
    ros.answer_help("controller", SUMMARY, ControllerConfig, args)
    ros.ensure_localhost_discovery()
    ros.run_node(ControllerNode, args)


if __name__ == "__main__":
    main()
