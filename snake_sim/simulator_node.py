"""``simulator`` node: the robot's physics behind ROS topics (lockstep or real time).

Publishes /joint_states every control period (+ /clock), and at a decimated rate /snake/pose,
/snake/odom, /snake/links, /snake/markers, /diagnostics. Applies /joint_command (u_k, phi*_k,
phid*_k) with the gains from /joint_command/gains through snake_sim.fixed_step.
"""

from __future__ import annotations

import math
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, Quaternion
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool, Trigger
from visualization_msgs.msg import Marker, MarkerArray

from snake_control.controller import JointCommand

from . import ros_common as rc
from .fixed_step import COMMAND_MODES, INTEGRATORS, CommandAnchor, FixedStepIntegrator, SimulationDiverged
from .model import SnakeModel
from .params import ParameterError, load_preset

MODES = ("lockstep", "realtime")
HISTORY = 2000  # published states kept to anchor late realtime commands (2 s at 1 ms)


def yaw_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


@dataclass
class Counters:
    steps: int = 0
    rejected: int = 0
    stale: int = 0
    timeouts: int = 0
    late_ticks: int = 0  # ticks that had to catch up more than one period
    dropped_periods: int = 0  # periods given up on because the simulator was too far behind
    max_lateness: float = 0.0
    lateness_sum: float = 0.0
    lateness_count: int = 0


class SimulatorNode(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("simulator", **kwargs)
        p = self._declare_parameters()
        self.model = SnakeModel(p["robot"])
        self.n = self.model.n
        self.names = rc.joint_names(self.n)
        self.dt_ns = p["dt_ns"]
        self.dt = self.dt_ns * 1e-9
        self.mode = p["mode"]
        self.integrator = FixedStepIntegrator(self.model, integrator=p["integrator"], mode=p["command_mode"],
                                              substeps=p["substeps"])
        self.decimation = p["decimation"]
        self.command_timeout = p["command_timeout"]
        self.kp = np.full(self.n - 1, p["kp"])
        self.kd = np.full(self.n - 1, p["kd"])
        self.x0 = self.model.state_from_joints(p["phi0"], p["phid0"], heading=p["pose"][2],
                                               p=(p["pose"][0], p["pose"][1]))
        self.x = self.x0.copy()
        self.stop_distance = p["stop_distance"]
        self.reached = False
        self.k = 0
        self.effort = np.zeros(self.n - 1)
        self.paused = p["start_paused"]  # so that late subscribers (recorders, tests) see t = 0
        self.failed: str | None = None
        self.counters = Counters()
        self.last_command: JointCommand | None = None
        self.last_command_stamp: int | None = None  # realtime: the stamp of the state it answers
        self.history: OrderedDict[int, tuple[np.ndarray, np.ndarray]] = OrderedDict()
        self.waiting_since = time.monotonic()
        self.wall_start = time.monotonic()
        self.last_diag_wall = self.wall_start
        self.last_diag_steps = 0
        self.last_diag_dropped = 0
        self.physics_seconds = 0.0
        zeros = np.zeros(self.n - 1)
        self.zero_command = JointCommand(effort=zeros, position=zeros, velocity=zeros, kp=zeros, kd=zeros)

        self.pub_joints = self.create_publisher(JointState, rc.TOPIC_JOINT_STATES, rc.QOS_STREAM)
        self.pub_clock = self.create_publisher(Clock, rc.TOPIC_CLOCK, rc.QOS_CLOCK)
        self.pub_pose = self.create_publisher(PoseStamped, rc.TOPIC_POSE, 10)
        self.pub_odom = self.create_publisher(Odometry, rc.TOPIC_ODOM, rc.QOS_STREAM)
        self.pub_links = self.create_publisher(PoseArray, rc.TOPIC_LINKS, 10)
        self.pub_markers = self.create_publisher(MarkerArray, rc.TOPIC_MARKERS, 10)
        self.pub_diag = self.create_publisher(DiagnosticArray, rc.TOPIC_DIAGNOSTICS, 10)
        self.create_subscription(JointState, rc.TOPIC_JOINT_COMMAND, self.on_command, rc.QOS_STREAM)
        self.create_subscription(Float64MultiArray, rc.TOPIC_GAINS, self.on_gains, rc.QOS_LATCHED)
        if self.mode == "realtime":
            self.create_subscription(Float64MultiArray, rc.TOPIC_EFFORT_COMMANDS, self.on_effort_array, 10)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.create_service(SetBool, "~/pause", self.on_pause)
        if self.mode == "lockstep":
            self.create_timer(min(0.1, self.command_timeout / 2), self.on_watchdog)
        else:
            self.create_timer(self.dt, self.on_realtime_tick)
        self.create_timer(1.0, self.publish_diagnostics)
        self.get_logger().info(
            f"simulator: n = {self.n}, preset {p['robot'].name}, {self.mode}, dt = {self.dt * 1e3:g} ms, "
            f"{p['integrator']} ({p['command_mode']} commands), "
            f"{self.integrator.substep_count(self.x, self.dt, self.kd)} substeps")
        self.publish_state()

    # --- parameters -------------------------------------------------------------------------------
    def _declare_parameters(self) -> dict:
        d = self.declare_parameter
        preset = d("preset", "paper").value
        n = d("n", 10).value
        current = d("current", [0.0, 0.0]).value
        pose = d("initial_pose", [0.0, 0.0, 0.0]).value
        phi0 = d("initial_joint_positions", Parameter.Type.DOUBLE_ARRAY).value
        phid0 = d("initial_joint_velocities", Parameter.Type.DOUBLE_ARRAY).value
        integrator = d("integrator", "rk4").value
        substeps = d("substeps", 0).value
        period = d("control_period", 0.001).value
        mode = d("mode", "lockstep").value
        command_mode = d("command_mode", "impedance").value
        decimation = d("publish_decimation", 20).value
        timeout = d("command_timeout", 1.0).value
        kp = d("default_kp", 200.0).value
        kd = d("default_kd", 5.0).value
        stop_distance = d("stop_distance", 0.0).value
        start_paused = d("start_paused", False).value
        try:
            robot = load_preset(preset, n=n, current=tuple(rc.float_list(current, "current")))
        except (ParameterError, ValueError) as exc:
            raise ValueError(f"invalid robot parameters: {exc}") from None
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if command_mode not in COMMAND_MODES:
            raise ValueError(f"command_mode must be one of {COMMAND_MODES}, got {command_mode!r}")
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {integrator!r}")
        if not (period > 0 and math.isfinite(period)):
            raise ValueError(f"control_period must be > 0 s, got {period}")
        if substeps < 0 or decimation < 1 or not timeout > 0:
            raise ValueError("substeps must be >= 0 (0 = auto), publish_decimation >= 1, command_timeout > 0")
        pose = rc.float_list(pose, "initial_pose")
        if len(pose) != 3:
            raise ValueError(f"initial_pose must be [x, y, yaw], got {pose}")
        phi0 = np.zeros(robot.n - 1) if phi0 is None or len(phi0) == 0 else np.asarray(phi0, float)
        phid0 = np.zeros(robot.n - 1) if phid0 is None or len(phid0) == 0 else np.asarray(phid0, float)
        for name, arr in (("initial_joint_positions", phi0), ("initial_joint_velocities", phid0)):
            if arr.shape != (robot.n - 1,) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be {robot.n - 1} finite values, got {arr.tolist()}")
        if not (kp > 0 and kd > 0):
            raise ValueError("default_kp and default_kd must be > 0")
        return dict(robot=robot, dt_ns=int(round(period * 1e9)), mode=mode, command_mode=command_mode,
                    integrator=integrator, substeps="auto" if substeps == 0 else int(substeps),
                    decimation=int(decimation), command_timeout=float(timeout), kp=float(kp), kd=float(kd),
                    pose=pose, phi0=phi0, phid0=phid0, stop_distance=float(stop_distance),
                    start_paused=bool(start_paused))

    # --- inputs -----------------------------------------------------------------------------------
    def _reject(self, what: str, reason: str) -> None:
        self.counters.rejected += 1
        self.get_logger().warn(f"rejected {what}: {reason} ({self.counters.rejected} rejected so far)",
                               throttle_duration_sec=1.0)

    def parse_command(self, msg: JointState) -> JointCommand:
        rc.check_names(msg.name, self.names)
        m = self.n - 1
        effort = rc.checked_array("effort", msg.effort, m)
        impedance = self.integrator.mode == "impedance"
        position = rc.checked_array("position", msg.position, m, allow_empty=not impedance)
        velocity = rc.checked_array("velocity", msg.velocity, m, allow_empty=not impedance)
        zeros = np.zeros(m)
        return JointCommand(effort=effort, position=position if position is not None else zeros,
                            velocity=velocity if velocity is not None else zeros, kp=self.kp, kd=self.kd)

    def on_command(self, msg: JointState) -> None:
        try:
            cmd = self.parse_command(msg)
        except rc.MessageRejected as exc:
            self._reject("joint command", str(exc))
            return
        stamp = rc.stamp_ns(msg.header.stamp)
        if self.mode == "realtime":
            if stamp not in self.history:
                self.counters.stale += 1  # answers no state we published recently: cannot anchor it
                return
            if self.last_command_stamp is None or stamp > self.last_command_stamp:
                self.last_command, self.last_command_stamp = cmd, stamp
            return
        if stamp != self.k * self.dt_ns:
            self.counters.stale += 1  # an answer to a state already advanced past (e.g. a resend)
            return
        if self.paused or self.failed:
            self.last_command = cmd
            return
        self.advance(cmd)

    def on_gains(self, msg: Float64MultiArray) -> None:
        m = self.n - 1
        try:
            gains = rc.checked_array("gains", msg.data, 2 * m)
            if np.any(gains <= 0):
                raise rc.MessageRejected("gains must all be > 0")
        except rc.MessageRejected as exc:
            self._reject("gains", str(exc))
            return
        self.kp, self.kd = gains[:m].copy(), gains[m:].copy()
        self.get_logger().info("joint servo gains updated")

    def on_effort_array(self, msg: Float64MultiArray) -> None:
        try:
            effort = rc.checked_array("effort command", msg.data, self.n - 1)
        except rc.MessageRejected as exc:
            self._reject("effort command", str(exc))
            return
        zeros = np.zeros(self.n - 1)
        # Pure torque command (ros2_control effort interface): no PD correction inside the period.
        self.last_command = JointCommand(effort=effort, position=zeros, velocity=zeros, kp=zeros, kd=zeros)
        self.last_command_stamp = None

    def on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.x = self.x0.copy()
        self.reached = False
        self.effort = np.zeros(self.n - 1)
        self.failed = None
        self.history.clear()
        self.last_command, self.last_command_stamp = None, None
        response.success = True
        response.message = f"state reset to the initial state at sim time {self.k * self.dt:.3f} s (time keeps running)"
        self.publish_state()
        return response

    def on_pause(self, request: SetBool.Request, response: SetBool.Response) -> SetBool.Response:
        self.paused = bool(request.data)
        response.success = True
        response.message = "paused" if self.paused else "running"
        if self.mode == "realtime" and not self.paused:
            self.wall_start = time.monotonic() - self.k * self.dt  # sim time resumes where it stopped
        if not self.paused and self.mode == "lockstep":
            self.publish_state(resend=True)  # whoever joined during the pause sees the current state
            if self.last_command is not None:
                cmd, self.last_command = self.last_command, None
                self.advance(cmd)
        return response

    # --- stepping ---------------------------------------------------------------------------------
    def advance(self, cmd: JointCommand, answers: int | None = None) -> None:
        """One control period; ``answers`` is the stamp of the state cmd was computed from if older."""
        t0 = time.perf_counter()
        anchor = None
        if answers is not None and answers != self.k * self.dt_ns:
            phi, phid = self.history[answers]
            anchor = CommandAnchor(age=(self.k * self.dt_ns - answers) * 1e-9, phi=phi, phid=phid)
        try:
            res = self.integrator.step(self.x, self.dt, cmd, anchor)
        except SimulationDiverged as exc:
            self.failed = str(exc)
            self.get_logger().error(f"simulation stopped at t = {self.k * self.dt:.4f} s: {exc}")
            self.publish_diagnostics()
            return
        self.physics_seconds += time.perf_counter() - t0
        self.x = res.x
        self.effort = res.effort
        self.k += 1
        self.counters.steps += 1
        n = self.n
        if self.stop_distance > 0 and math.hypot(*(self.x[n : n + 2] - self.x0[n : n + 2])) >= self.stop_distance:
            self.reached = self.paused = True
            self.get_logger().info(f"swam {self.stop_distance:g} m at t = {self.k * self.dt:.3f} s; stopped")
            self.publish_state(resend=True)
            self.publish_diagnostics()
            return
        self.publish_state()

    def on_watchdog(self) -> None:
        if self.paused or self.failed:
            return
        waited = time.monotonic() - self.waiting_since
        if waited > self.command_timeout:
            self.counters.timeouts += 1
            self.get_logger().warn(f"no command for t = {self.k * self.dt:.4f} s after {waited:.1f} s; waiting "
                                   "(never advancing on a stale command)", throttle_duration_sec=5.0)
        if waited > 0.2:
            self.publish_state(resend=True)  # a controller that started late missed it

    def on_realtime_tick(self) -> None:
        if self.paused or self.failed:
            return
        due = int((time.monotonic() - self.wall_start) / self.dt)
        behind = due - self.k
        if behind <= 0:
            return
        lateness = (time.monotonic() - self.wall_start) - (self.k + 1) * self.dt
        c = self.counters
        c.max_lateness = max(c.max_lateness, lateness)
        c.lateness_sum += max(lateness, 0.0)
        c.lateness_count += 1
        if behind > 1:
            c.late_ticks += 1
        cmd = self.last_command or self.zero_command
        for _ in range(min(behind, 10)):  # catch up, but never spiral
            if self.last_command_stamp is not None and self.last_command_stamp not in self.history:
                break  # a reset dropped the state it answers
            self.advance(cmd, self.last_command_stamp)
            if self.failed:
                return
        if behind > 10:
            c.dropped_periods += behind - 10
            self.wall_start += (behind - 10) * self.dt  # drop what cannot be caught up; sim time slips

    # --- outputs ----------------------------------------------------------------------------------
    def publish_state(self, resend: bool = False) -> None:
        stamp = rc.to_stamp(self.k * self.dt_ns)
        n, D, x = self.n, self.model.mats.D, self.x
        js = JointState()
        js.header.stamp = stamp
        js.name = self.names
        phi, phid = D @ x[:n], D @ x[n + 2 : 2 * n + 2]
        js.position = phi.tolist()
        js.velocity = phid.tolist()
        if self.mode == "realtime":
            self.history[self.k * self.dt_ns] = (phi, phid)
            while len(self.history) > HISTORY:
                self.history.popitem(last=False)
        js.effort = self.effort.tolist()
        self.pub_clock.publish(Clock(clock=stamp))
        self.pub_joints.publish(js)
        self.waiting_since = time.monotonic()
        if resend or self.k % self.decimation == 0:
            self.publish_slow(stamp)

    def publish_slow(self, stamp) -> None:
        n, x, model = self.n, self.x, self.model
        heading = model.heading(x)
        px, py = float(x[n]), float(x[n + 1])
        pose = Pose()
        pose.position.x, pose.position.y = px, py
        pose.orientation = yaw_quaternion(heading)
        ps = PoseStamped()
        ps.header.stamp, ps.header.frame_id, ps.pose = stamp, "odom", pose
        self.pub_pose.publish(ps)
        pdx, pdy = float(x[2 * n + 2]), float(x[2 * n + 3])
        od = Odometry()
        od.header.stamp, od.header.frame_id, od.child_frame_id = stamp, "odom", "base_link"
        od.pose.pose = pose
        od.twist.twist.linear.x = model.forward_velocity(x)
        od.twist.twist.linear.y = -pdx * math.sin(heading) + pdy * math.cos(heading)
        od.twist.twist.angular.z = float(np.mean(x[n + 2 : 2 * n + 2]))
        self.pub_odom.publish(od)
        X, Y = model.link_positions(x)
        links = PoseArray()
        links.header.stamp, links.header.frame_id = stamp, "odom"
        markers = MarkerArray()
        half = model.params.l
        for i in range(n):
            lp = Pose()
            lp.position.x, lp.position.y = float(X[i]), float(Y[i])
            lp.orientation = yaw_quaternion(float(x[i]))
            links.poses.append(lp)
            mk = Marker()
            mk.header.stamp, mk.header.frame_id = stamp, "odom"
            mk.ns, mk.id, mk.type, mk.action = "links", i, Marker.CUBE, Marker.ADD
            mk.pose = lp
            mk.scale.x, mk.scale.y, mk.scale.z = 2 * half * 0.95, 0.06, 0.06
            head = i == n - 1
            mk.color.r, mk.color.g, mk.color.b, mk.color.a = (0.9, 0.5, 0.1, 1.0) if head else (0.2, 0.5, 0.9, 1.0)
            markers.markers.append(mk)
        self.pub_links.publish(links)
        self.pub_markers.publish(markers)

    def publish_diagnostics(self) -> None:
        now = time.monotonic()
        c = self.counters
        rate = (c.steps - self.last_diag_steps) / max(now - self.last_diag_wall, 1e-9)
        dropped_now = c.dropped_periods - self.last_diag_dropped
        self.last_diag_wall, self.last_diag_steps, self.last_diag_dropped = now, c.steps, c.dropped_periods
        st = DiagnosticStatus(name="underwater_snake/simulator", hardware_id="simulated_snake")
        if self.failed:
            st.level, st.message = DiagnosticStatus.ERROR, f"stopped: {self.failed}"
        elif c.timeouts and self.mode == "lockstep" and now - self.waiting_since > self.command_timeout:
            st.level, st.message = DiagnosticStatus.WARN, "waiting for a joint command"
        elif self.mode == "realtime" and not self.paused and (dropped_now or rate * self.dt < 0.9):
            st.level, st.message = DiagnosticStatus.WARN, "falling behind real time"
        else:
            st.level = DiagnosticStatus.OK
            st.message = "reached stop_distance" if self.reached else "paused" if self.paused else "running"
        sim_time = self.k * self.dt
        wall = now - self.wall_start
        values = {
            "mode": self.mode, "command_mode": self.integrator.mode, "integrator": self.integrator.integrator,
            "sim_time": f"{sim_time:.6f}", "steps": str(c.steps), "step_rate_hz": f"{rate:.1f}",
            "real_time_factor": f"{rate * self.dt:.3f}", "rejected_commands": str(c.rejected),
            "stale_commands": str(c.stale), "command_timeouts": str(c.timeouts),
            "physics_seconds": f"{self.physics_seconds:.3f}", "wall_seconds": f"{wall:.3f}",
            "numerical_health": "diverged" if self.failed else "ok", "reached": str(self.reached).lower(),
        }
        if self.mode == "realtime":
            mean = c.lateness_sum / c.lateness_count if c.lateness_count else 0.0
            values.update(late_ticks=str(c.late_ticks), dropped_periods=str(c.dropped_periods),
                          max_lateness_s=f"{c.max_lateness:.6f}",
                          mean_lateness_s=f"{mean:.6f}")
        st.values = [KeyValue(key=k, value=v) for k, v in values.items()]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = rc.to_stamp(self.k * self.dt_ns)
        self.pub_diag.publish(arr)


def main(args=None) -> None:
    rc.ensure_localhost_discovery()
    rc.run_node(SimulatorNode, args)


if __name__ == "__main__":
    main()
