"""``simulator`` node: the robot's physics behind ROS topics (lockstep or real time).

Publishes /joint_states every control period, /clock every ``clock_decimation``-th period, and every
``publish_decimation``-th period /snake/odom and /snake/applied_work (the exact joint work so far) at
the periods k = 0, d, 2d, ... and /snake/pose, /snake/links and /snake/markers (with every
``marker_decimation``-th pose) half a decimation later; /diagnostics once a second. The stepping, its
timing and its bookkeeping are :class:`snake_sim.engine.session.SimulationSession`; this node turns messages into calls
on it and its events into messages.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray, PoseStamped
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import PublisherEventCallbacks
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import QoSProfile
from rclpy.timer import Timer
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from snake_sim import topics
from snake_sim.engine.session import Event
from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.physics.servo import JointCommand
from snake_sim.robot.robot_description import TopicBasedHardware, urdf
from snake_sim.ros import cdr
from snake_sim.ros import interface as ros
from snake_sim.ros.body_messages import BodyMessages
from snake_sim.ros.in_process import Trampoline
from snake_sim.ros.topic_commands import CommandRefused, TopicCommands

DIAGNOSTIC_LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}


SUMMARY = ("The simulator: the underwater snake robot (eqs. 1-18) stepped one control period per "
           "/joint_command (lockstep) or on the wall clock (realtime); publishes /joint_states, /clock, "
           "/snake/odom, /snake/pose, /snake/links, /snake/markers, /snake/applied_work, /diagnostics.")


class SimulatorNode(Node):
    """The simulator: states out every period, joint commands in; it wires a SimulationSession."""

    def __init__(self, **kwargs) -> None:
        super().__init__("simulator", **kwargs)
        self.config = SimulatorConfig(**ros.declare_fields(self, SimulatorConfig))
        self.session = self.config.session(listener=self.on_session_event)  # ValueError: exit 2
        self.model = self.session.model
        self.names = ros.joint_names(self.model.n)
        self.name_tuple = tuple(self.names)
        self.rejected = 0
        joints = self.model.n - 1
        # Every period's messages go out as CDR bytes and the commands come in as bytes: rclpy's
        # conversion to and from message objects was half the cost of each (snake_sim.ros.cdr).
        self.work_encoder = cdr.JointStateEncoder([topics.APPLIED_WORK_NAME], 1, 1, 0)
        self.joints_encoder = cdr.JointStateEncoder(self.names, joints, joints, joints)
        self.command_decoder = cdr.JointStateDecoder(self.names)
        self.zero_joints = np.zeros(joints)
        self.body = BodyMessages(self.model)
        # What the sensors and the bus deliver (the session's, off by default) is what /joint_states
        # carries; the truth stays in /snake/applied_work and /snake/odom.
        self.last_measured: tuple | None = None  # a resend repeats the last delivery: no new draws
        self._create_publishers()
        self._subscribe_commands()
        self._create_services_and_timers()
        integrator = self.session.integrator
        self.get_logger().info(
            f"simulator: n = {self.model.n}, preset {self.model.params.name}, {self.session.mode}, "
            f"dt = {self.session.dt * 1e3:g} ms, {integrator.integrator} ({integrator.mode} commands), "
            f"{integrator.substep_count(self.session.x, self.session.dt, self.session.kd)} substeps")
        self.publish_state()

    def _publisher(self, kind: type, topic: str, qos: QoSProfile | int) -> Publisher:
        # Who each state topic reaches (this side's matches: a subscriber discovered elsewhere may not be
        # matched here yet) is in the diagnostics, sent again at each change: a launcher releases the
        # simulator only once every listener would get t = 0.
        matched = PublisherEventCallbacks(matched=lambda _status: self.publish_diagnostics())
        return self.create_publisher(kind, topic, qos, event_callbacks=matched)

    def _create_publishers(self) -> None:
        pub = self._publisher
        self.pub_joints = pub(JointState, topics.JOINT_STATES, ros.QOS_STREAM)
        self.pub_clock = pub(Clock, topics.CLOCK, ros.QOS_CLOCK)
        self.pub_pose = pub(PoseStamped, topics.POSE, 10)
        self.pub_odom = pub(Odometry, topics.ODOM, ros.QOS_STREAM)
        self.pub_work = pub(JointState, topics.APPLIED_WORK, ros.QOS_STREAM)
        self.pub_links = pub(PoseArray, topics.LINKS, 10)
        self.pub_markers = pub(MarkerArray, topics.MARKERS, 10)
        self.pub_tf = pub(TFMessage, topics.TF, ros.QOS_TF)
        # The URDF, latched as robot_state_publisher offers it: RViz's RobotModel and Foxglove read it.
        self.pub_description = self.create_publisher(String, topics.ROBOT_DESCRIPTION, ros.QOS_LATCHED)
        c = self.config
        hardware = TopicBasedHardware(c.joint_commands_topic, c.joint_states_topic, c.joint_command_interface)
        self.pub_description.publish(String(data=urdf(self.model.params, hardware=hardware)))
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.state_publishers: tuple[Publisher, ...] = (
            self.pub_joints, self.pub_clock, self.pub_pose, self.pub_odom, self.pub_work, self.pub_links,
            self.pub_markers, self.pub_tf)

    def _subscribe_commands(self) -> None:
        self.topic_commands: TopicCommands | None = None
        if self.config.hardware_interface == "topic_based":
            # The robot's hardware for ros2_control: commands by joint name in, states out, and no
            # /joint_command (two command sources would each step a lockstep simulator).
            self.topic_commands = TopicCommands(self.names)
            self.velocity_gain = np.full(self.model.n - 1, self.config.velocity_gain)
            self.pub_robot_states = self._publisher(JointState, self.config.joint_states_topic, ros.QOS_STREAM)
            self.state_publishers += (self.pub_robot_states,)
            self.create_subscription(JointState, self.config.joint_commands_topic, self.on_robot_command,
                                     ros.QOS_ROBOT_COMMANDS, raw=True)
        else:
            self.sub_command = self.create_subscription(JointState, topics.JOINT_COMMAND, self.on_command,
                                                        ros.QOS_STREAM, raw=True)
        # Composed with the controller (snake_sim.ros.in_process): where each state goes in the process, as data.
        self.hand_state: Callable[[cdr.JointStateData], None] | None = None
        self.trampoline: Trampoline | None = None
        self.create_subscription(Float64MultiArray, topics.GAINS, self.on_gains, ros.QOS_LATCHED)
        if self.session.mode == "realtime" and self.topic_commands is None:
            self.create_subscription(Float64MultiArray, topics.EFFORT_COMMANDS, self.on_effort_array, 10)

    def _create_services_and_timers(self) -> None:
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.create_service(SetBool, "~/pause", self.on_pause)
        if self.session.mode == "realtime":
            self.tick_timer: Timer | None = self.create_timer(self.session.dt, self.session.tick)
        else:
            self.tick_timer = None
            self.create_timer(min(0.1, self.config.command_timeout / 2), self.on_watchdog)
        self.create_timer(1.0, self.publish_diagnostics)
        self.add_on_set_parameters_callback(self.on_set_parameters)

    def take_over_ticks(self) -> ros.Ticks | None:
        """Realtime: the periodic stepping for the caller's spin loop to run at its deadlines
        (:func:`ros_interface.spin`) instead of the 1 kHz rclpy timer, which cost more CPU and lateness
        (docs/ros.md); None in lockstep."""
        if self.tick_timer is None:
            return None
        self.destroy_timer(self.tick_timer)
        self.tick_timer = None
        return ros.Ticks(self.session.seconds_until_due, self.session.tick)

    def _reject(self, what: str, reason: str) -> None:
        self.rejected += 1
        self.get_logger().warn(f"rejected {what}: {reason} ({self.rejected} rejected so far)",
                               throttle_duration_sec=1.0)

    def on_command(self, data: bytes) -> None:
        """A /joint_command (sensor_msgs/JointState as CDR bytes)."""
        joints = self.model.n - 1
        impedance = self.session.integrator.mode == "impedance"
        try:
            msg = self.command_decoder(data)
            ros.check_names(msg.name, self.names)
            effort = ros.checked_array("effort", msg.effort, joints)
            check = ros.checked_array if impedance else ros.optional_array
            position, velocity = (check(field, values, joints)
                                  for field, values in (("position", msg.position), ("velocity", msg.velocity)))
        except (cdr.CdrError, ros.MessageRejected) as exc:
            self._reject("joint command", str(exc))
            return
        self.take_command(msg.stamp_ns, position, velocity, effort)

    def take_command(self, stamp_ns: int, position: np.ndarray | None, velocity: np.ndarray | None,
                     effort: np.ndarray) -> None:
        """The controller's answer to the state stamped ``stamp_ns``: from /joint_command, or handed over
        in the process (composed)."""
        zeros = self.zero_joints
        command = JointCommand(effort=effort, position=zeros if position is None else position,
                               velocity=zeros if velocity is None else velocity,
                               kp=self.session.kp, kd=self.session.kd)
        self.session.offer(command, stamp_ns)

    def connect_in_process(self, hand_state: Callable[[cdr.JointStateData], None], trampoline: Trampoline) -> None:
        """Composed: hand every state to ``hand_state`` through ``trampoline`` and take commands from
        :meth:`take_command` only (no /joint_command subscription, so no answer arrives twice); the
        topics stay published for everyone else."""
        if self.topic_commands is not None:
            raise ValueError("hardware_interface topic_based takes its commands from ros2_control, not from the "
                             "controller node: do not compose them")
        self.destroy_subscription(self.sub_command)
        self.hand_state, self.trampoline = hand_state, trampoline

    def on_robot_command(self, data: bytes) -> None:
        """A command from ros2_control's topic-based hardware interface (sensor_msgs/JointState bytes)."""
        if self.topic_commands is None:
            return  # subscribed only with hardware_interface topic_based
        try:
            msg = self.command_decoder(data)
            unknown = self.topic_commands.update(msg.name, msg.position, msg.velocity, msg.effort)
        except (cdr.CdrError, CommandRefused) as exc:
            self._reject("robot joint command", str(exc))
            return
        if unknown:
            self.get_logger().warn(f"ignoring command names that are not this robot's joints: {', '.join(unknown)} "
                                   f"(its joints: {self.names[0]} ... {self.names[-1]}; said once per name)")
        s = self.session
        setpoint = self.topic_commands.setpoint(s.kp, s.kd, self.velocity_gain)
        if s.mode == "realtime":
            s.hold_setpoint(setpoint)
        else:  # lockstep: every command answers the state last published
            s.offer(setpoint, s.newest_stamp)

    def on_gains(self, msg: Float64MultiArray) -> None:
        """New servo gains (kp then kd, one per joint)."""
        joints = self.model.n - 1
        try:
            gains = ros.checked_array("gains", msg.data, 2 * joints)
            self.session.set_gains(gains[:joints], gains[joints:])
        except (ros.MessageRejected, ValueError) as exc:
            self._reject("gains", str(exc))
            return
        self.get_logger().info("joint servo gains updated")

    def on_effort_array(self, msg: Float64MultiArray) -> None:
        """A torque command as an array (ros2_control's effort interface)."""
        try:
            self.session.hold_torque(ros.checked_array("effort command", msg.data, self.model.n - 1))
        except ros.MessageRejected as exc:
            self._reject("effort command", str(exc))

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """~/reset: back to the initial state, unless allow_reset is false."""
        if not self.config.allow_reset:
            response.success = False
            response.message = ("reset refused: allow_reset is false (swim sets it: a swim's energy and distance "
                                "come from one run)")
            return response
        self.session.reset()
        response.success = True
        response.message = (f"state reset to the initial state at sim time {self.session.t:.3f} s "
                            "(time keeps running)")
        return response

    def on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        """~/pause: pause or run (refused past the stop distance)."""
        if self.tick_timer is not None and not request.data:
            # The timer's phase is where the session's schedule restarts: otherwise every tick runs a
            # fixed fraction of a period late, all of it phase.
            self.tick_timer.reset()
        response.success = self.session.set_paused(request.data)
        response.message = ("paused" if request.data else "running") if response.success else (
            "stays stopped: the stop distance is reached (raise stop_distance or reset to run on)")
        return response

    def on_set_parameters(self, params) -> SetParametersResult:
        """A runtime parameter change, refused with its reason when impossible."""
        try:
            config = self.config.changed({p.name: p.value for p in params})
        except (ValueError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.config = config
        self.session.change_rules(stop_distance=config.stop_distance, command_timeout=config.command_timeout,
                                  stall_error_after=config.stall_error_after)
        return SetParametersResult(successful=True)

    def on_watchdog(self) -> None:
        """Lockstep: warn, then report a stall, while no command answers."""
        waited = self.session.watchdog()
        if waited is None:
            return
        if waited > self.session.rules.stall_error_after:
            self.get_logger().error(f"stalled: no command for t = {self.session.t:.4f} s after {waited:.1f} s",
                                    throttle_duration_sec=5.0)
        else:
            self.get_logger().warn(f"no command for t = {self.session.t:.4f} s after {waited:.1f} s; waiting "
                                   "(never advancing on a stale command)", throttle_duration_sec=5.0)

    # --- outputs ----------------------------------------------------------------------------------
    def on_session_event(self, event: Event) -> None:
        """Publish what the session's event calls for (a failure, the stop distance)."""
        if event is Event.FAILED:
            self.get_logger().error(f"simulation stopped at t = {self.session.t:.4f} s: {self.session.failed}")
            self.publish_diagnostics()
        elif event is Event.REACHED:
            s = self.session
            self.get_logger().info(f"swam {s.rules.stop_distance:g} m at t = {s.t:.3f} s; stopped")
            self.publish_state(resend=True)
            self.publish_diagnostics()
        else:
            self.publish_state(resend=event in (Event.RESEND, Event.UNANSWERED), motion=event is not Event.UNANSWERED)

    def publish_state(self, resend: bool = False, motion: bool = True) -> None:
        """The state, and the decimated topics when due or (``resend``) at once. ``motion``: with them the
        work and odometry; not when the state is only repeated for a late controller: between two
        odometry stamps (a loop paused by the guidance just after a path's last odometry) that sample
        would carry the monitor's totals past the end the guidance reported, whenever the timer fired."""
        s = self.session
        for reading in self.state_readings(resend):
            joint_states = self.joints_encoder.encode(*reading)
            self.pub_joints.publish(joint_states)
            if self.topic_commands is not None:
                self.pub_robot_states.publish(joint_states)
            if self.hand_state is not None and self.trampoline is not None:
                stamp_ns, phi, phid, effort = reading
                self.trampoline.post(self.hand_state, cdr.JointStateData(stamp_ns, "", self.name_tuple, phi, phid,
                                                                         effort))
        if resend or s.k % self.config.clock_decimation == 0:
            self.pub_clock.publish(cdr.encode_clock(s.stamp_ns))
        # The decimated topics in two halves, half a decimation apart: each one is a burst of messages
        # for the monitor, the recorder and the launcher, and one burst per decimation set the realtime
        # p99 lateness (docs/ros.md).
        d = self.config.publish_decimation
        if (resend and motion) or s.k % d == 0:
            self.publish_motion()
        if resend or s.k % d == d // 2:
            self.publish_view(markers=resend or (s.k // d) % self.config.marker_decimation == 0)

    def state_readings(self, resend: bool) -> list[tuple]:
        """The /joint_states to publish now as (stamp ns, phi, phid, effort): the true state, or what the
        sensors and the bus deliver."""
        s = self.session
        if s.bus.sensors is None:
            phi, phid = s.joints()
            return [(s.stamp_ns, phi, phid, s.effort)]
        out = s.take_outbox()
        if out:
            self.last_measured = out[-1]
        elif resend and self.last_measured is not None:
            out = [self.last_measured]  # the same reading again: a resend draws no new noise
        return out

    def publish_motion(self) -> None:
        """/snake/applied_work and /snake/odom, at the same stamp: what the monitor and the guidance take."""
        s = self.session
        self.pub_work.publish(self.work_encoder.encode(s.stamp_ns, [s.applied_work], [s.power()]))
        self.pub_odom.publish(self.body.odometry(s.x, s.stamp_ns))

    def publish_view(self, markers: bool) -> None:
        """/snake/pose, /snake/links, /tf and (if ``markers``) /snake/markers: for watching and for the
        launcher."""
        s = self.session
        pose, links = self.body.view(s.x, s.stamp_ns)
        self.pub_pose.publish(pose)
        self.pub_links.publish(links)
        self.pub_tf.publish(self.body.transforms(s.x, s.stamp_ns))
        if markers:
            self.pub_markers.publish(self.body.marker_bytes())

    def publish_diagnostics(self) -> None:
        """The simulator's status on /diagnostics."""
        d = self.session.diagnose()
        values = {**d.values, "rejected_commands": str(self.rejected)}
        if self.session.bus.sensors is not None:
            values["states_lost"] = str(self.session.bus.sensors.line.lost)
        if self.session.bus.command_delay is not None:
            values["commands_lost"] = str(self.session.bus.command_delay.lost)
        values.update({topics.subscribers_key(p.topic_name): str(p.get_subscription_count())
                       for p in self.state_publishers})
        level, message = DIAGNOSTIC_LEVELS[d.level], d.message
        if (crowd := ros.domain_conflict(self)) is not None:
            level, message = DiagnosticStatus.ERROR, crowd
        st = DiagnosticStatus(name=topics.SIMULATOR_STATUS, hardware_id="simulated_snake",
                              level=level, message=message,
                              values=[KeyValue(key=k, value=v) for k, v in values.items()])
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = ros.to_stamp(self.session.stamp_ns)
        self.pub_diag.publish(arr)


def main(args=None) -> None:
    """``simulator``: the node, or its --help."""
    ros.answer_help("simulator", SUMMARY, SimulatorConfig, args)
    ros.ensure_localhost_discovery()
    ros.run_node(SimulatorNode, args)


if __name__ == "__main__":
    main()
