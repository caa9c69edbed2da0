"""``energy_monitor`` node: joint power, energy, P_avg, COT and distance.

energy_source ``joint_states`` (default; any simulator or real hardware): from /joint_states and
/snake/odom, with /joint_command, when present, supplying the torque just after each stamp.
``applied_work``: from the simulator's exact /snake/applied_work and /snake/odom, both at the pose
rate, so the monitor takes no 1 kHz stream at all and its energy does not depend on timing.

With a guidance node on /snake/guidance (a path swim) it also publishes the path's figures:
/snake/energy/energy_per_meter (J per metre of path), /snake/energy/cot_path (COT over the path's
length) and /snake/energy/cross_track_rms (m, after settling), every ``publish_decimation``-th
guidance message.

Uses message stamps only (snake_energy.monitor), so it gives the same numbers live and on a bag.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from snake_energy.monitor import MAX_STAMP_LEAD, EnergyBook, GuidanceTrack
from snake_energy.monitor_config import MonitorConfig
from snake_sim import stamps, topics
from snake_sim.node_params import check_ranges
from snake_sim.robot.params import ParameterError, load_preset
from snake_sim.ros import cdr
from snake_sim.ros import interface as ros

SUMMARY = ("The energy monitor: joint power, energy, P_avg, v_bar, COT and distance (eqs. 22-24) on "
           "/snake/energy/*, from /snake/applied_work or /joint_states, and /snake/odom.")


class EnergyMonitorNode(Node):
    """The energy monitor: power, energy, P_avg, v_bar and COT of the run, from the simulator's topics."""
    def __init__(self, **kwargs) -> None:
        super().__init__("energy_monitor", **kwargs)
        config = MonitorConfig(**ros.declare_fields(self, MonitorConfig))
        check_ranges(config)
        self.decimation = config.publish_decimation
        source, period, command_wait = config.energy_source, config.gait_period, config.command_wait
        try:
            robot = load_preset(config.preset, n=config.n)
        except ParameterError as exc:
            raise ValueError(str(exc)) from None
        self.book = EnergyBook(robot.total_mass, period, command_wait=None if command_wait == -1 else command_wait,
                               energy_source=source)
        self.n = robot.n
        self.names = ros.joint_names(self.n)
        self.samples = 0
        self.measured_samples = 0
        self.rejected = 0
        self.cycles_published = 0
        self.cot_published: tuple[float, float, float] | None = None
        self.energy_published = math.nan
        pub = lambda name: self.create_publisher(Float64, topics.energy(name), ros.QOS_STREAM)  # noqa: E731
        self.pub_power, self.pub_energy, self.pub_cot = pub("power"), pub("energy"), pub("cot")
        self.pub_distance, self.pub_p_avg, self.pub_v_bar = pub("distance"), pub("p_avg"), pub("v_bar")
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        # 1 s queues: on a busy machine the monitor may lag the loop and must not drop a sample. Deeper
        # reader histories are slow in these wheels (docs/ros.md).
        # Every input's first publisher is locked in: a stray one is refused and turns the status to ERROR.
        self.inputs = ros.TrustedInputs(self)
        subscribe = self.inputs.subscribe
        self.measured: EnergyBook | None = None  # eq. (22) from the published states beside the applied work
        if source == "applied_work" and config.measured_energy:
            self.measured = EnergyBook(robot.total_mass, period, energy_source="joint_states",
                                       command_wait=None if command_wait == -1 else command_wait)
            self.pub_measured = pub(topics.ENERGY_MEASURED)
            self.decoder = cdr.JointStateDecoder(self.names)
            subscribe(JointState, topics.JOINT_STATES, self.on_measured_joints, ros.QOS_DEEP, raw=True,
                      each_message=False)
            subscribe(JointState, topics.JOINT_COMMAND, self.on_measured_command, ros.QOS_DEEP, raw=True,
                      each_message=False)
        if source == "applied_work":
            self.work_decoder = cdr.JointStateDecoder([topics.APPLIED_WORK_NAME])
            subscribe(JointState, topics.APPLIED_WORK, self.on_applied_work, ros.QOS_DEEP, raw=True)
        else:
            # Two 1 kHz streams: read as CDR bytes, without rclpy's message objects (snake_sim.ros.cdr); their
            # publishers are counted once a second, not at every message.
            self.decoder = cdr.JointStateDecoder(self.names)
            subscribe(JointState, topics.JOINT_STATES, self.on_joints, ros.QOS_DEEP, raw=True, each_message=False)
            subscribe(JointState, topics.JOINT_COMMAND, self.on_command, ros.QOS_DEEP, raw=True, each_message=False)
        subscribe(Odometry, topics.ODOM, self.on_odom, ros.QOS_DEEP, raw=True)
        self.guidance = GuidanceTrack()
        self.pub_per_meter, self.pub_cot_path = pub("energy_per_meter"), pub("cot_path")
        self.pub_cross_track_rms = pub("cross_track_rms")
        subscribe(DiagnosticArray, topics.GUIDANCE, self.on_guidance, ros.QOS_DEEP)
        self.create_timer(1.0, self.publish_diagnostics)

    def _check_stamps(self, what: str, before: int) -> None:
        if self.book.stamps_ahead > before:
            self._reject(what, ValueError(f"stamped more than {MAX_STAMP_LEAD:g} s after the newest message of "
                                          "the simulator's other stream"))

    def _reject(self, what: str, exc: Exception) -> None:
        self.rejected += 1
        self.get_logger().warn(f"rejected {what}: {exc} ({self.rejected} so far)", throttle_duration_sec=1.0)

    def _decode(self, data: bytes, what: str, fields: tuple[str, ...]):
        """(stamp s, arrays of ``fields``) of a JointState's CDR bytes, or None (rejected and logged)."""
        try:
            msg = self.decoder(data)
            return stamps.stamp_seconds(msg.stamp_ns), ros.joint_arrays(msg, self.names, fields)
        except (cdr.CdrError, ros.MessageRejected) as exc:
            self._reject(what, exc)
            return None

    def on_joints(self, data: bytes) -> None:
        """A /joint_states (CDR bytes)."""
        if (decoded := self._decode(data, "joint state", ("velocity", "effort"))) is None:
            return
        t, (phid, u) = decoded
        self._expect_commands(self.book)
        ahead = self.book.stamps_ahead
        if not self.book.add_joint_sample(t, u, phid):
            self._check_stamps("joint state", ahead)
            return
        self.samples += 1
        if self.samples % self.decimation == 0:
            self.pub_power.publish(cdr.encode_float64(self.book.power))
            self._publish_energy(self.book.energy)
        self._publish_new_results()

    def on_measured_joints(self, data: bytes) -> None:
        """A /joint_states for the measured energy (applied_work with measured_energy)."""
        if (decoded := self._decode(data, "joint state", ("velocity", "effort"))) is None:
            return
        t, (phid, u) = decoded
        measured = self.measured
        if measured is None:
            return  # subscribed only with measured_energy
        self._expect_commands(measured)
        if measured.add_joint_sample(t, u, phid):
            self.measured_samples += 1
            if self.measured_samples % self.decimation == 0:
                self.pub_measured.publish(cdr.encode_float64(measured.energy))

    def _expect_commands(self, book) -> None:
        """Until the first command arrives, whether a controller publishes /joint_command: then the
        book waits for that first command rather than integrating the states before it without it."""
        if not (book.commands_expected or book.commands_seen):
            book.commands_expected = self.count_publishers(topics.JOINT_COMMAND) > 0

    def on_measured_command(self, data: bytes) -> None:
        """A /joint_command for the measured energy's book."""
        if (decoded := self._decode(data, "joint command", ("effort",))) is not None:
            t, (u,) = decoded
            if self.measured is not None:
                self.measured.add_command(t, u)

    def on_applied_work(self, data: bytes) -> None:
        """A /snake/applied_work (CDR bytes)."""
        try:
            msg = self.work_decoder(data)
            work, power = ros.applied_work(msg)
        except (cdr.CdrError, ros.MessageRejected) as exc:
            self._reject("applied work", exc)
            return
        ahead = self.book.stamps_ahead
        if not self.book.add_applied_work(stamps.stamp_seconds(msg.stamp_ns), work, power):
            self._check_stamps("applied work", ahead)
            return
        self.pub_power.publish(cdr.encode_float64(power))
        self._publish_energy(self.book.energy)
        self._publish_new_results()

    def _publish_energy(self, energy: float) -> None:
        if energy != self.energy_published:  # the pose's E(t) is often the value just sent
            self.energy_published = energy
            self.pub_energy.publish(cdr.encode_float64(energy))

    def on_command(self, data: bytes) -> None:
        """A /joint_command (CDR bytes): u_k, in force just after the stamp; removes the torque-jump bias of
        joint states alone."""
        if (decoded := self._decode(data, "joint command", ("effort",))) is None:
            return
        t, (u,) = decoded
        self.book.add_command(t, u)
        self._publish_new_results()

    def _publish_new_results(self) -> None:
        completed = len(self.book.energy_integral.completed)
        if completed > self.cycles_published:
            self.cycles_published = completed
            self.pub_p_avg.publish(cdr.encode_float64(self.book.p_avg))
        sample = self.book.cot_sample
        if sample is not None and sample is not self.cot_published:
            self.cot_published = sample
            self._publish_energy(sample[1])  # E and COT at the pose's stamp
            self.pub_cot.publish(cdr.encode_float64(sample[2]))

    def on_odom(self, data: bytes) -> None:
        """A /snake/odom (CDR bytes)."""
        try:
            msg = cdr.decode_odometry(data)
        except cdr.CdrError as exc:
            self._reject("odometry", exc)
            return
        (x, y, _), v = msg.position, float(msg.linear[0])
        if not all(math.isfinite(a) for a in (x, y, v)):
            self._reject("odometry", ValueError("NaN or inf"))
            return
        before, ahead = len(self.book.forward_integral.completed), self.book.stamps_ahead
        if not self.book.add_pose_sample(stamps.stamp_seconds(msg.stamp_ns), float(x), float(y), v):
            self._check_stamps("odometry", ahead)
        else:
            self.pub_distance.publish(cdr.encode_float64(self.book.distance))
            if len(self.book.forward_integral.completed) > before:
                self.pub_v_bar.publish(cdr.encode_float64(self.book.v_bar))
            self._publish_new_results()

    def on_guidance(self, msg: DiagnosticArray) -> None:
        """The guidance's status: the path's energy per metre and cross-track figures."""
        values = {kv.key: kv.value for st in msg.status for kv in st.values}
        self.guidance.add(stamps.stamp_seconds(msg.header.stamp), values)
        g = self.guidance
        if g.samples % self.decimation == 0 or g.last.get("complete") == "True":
            per_meter = g.energy_per_meter(self.book.energy)
            self.pub_per_meter.publish(cdr.encode_float64(per_meter))
            self.pub_cot_path.publish(cdr.encode_float64(per_meter / (self.book.total_mass * self.book.g)))
            self.pub_cross_track_rms.publish(cdr.encode_float64(g.summary()["cross_track_rms"]))

    def publish_diagnostics(self) -> None:
        """The monitor's figures and health on /diagnostics, with the stamp it has caught up to."""
        b = self.book
        st = DiagnosticStatus(name=topics.MONITOR_STATUS, level=DiagnosticStatus.OK,
                              message=f"{len(b.energy_integral.completed)} gait cycles")
        if b.first_stamp:  # it joined a run already under way: say so, the numbers start there
            st.level = DiagnosticStatus.WARN
            st.message = f"joined late: energy, P_avg and COT count from t = {b.first_stamp:.3f} s; " + st.message
        if problems := self.inputs.problems():
            st.level, st.message = DiagnosticStatus.ERROR, "; ".join(problems)
        st.values = [KeyValue(key=k, value=f"{v:.6g}") for k, v in (
            ("energy_J", b.energy), ("p_avg_W", b.p_avg), ("v_bar_m_s", b.v_bar), ("cot", b.cot),
            ("distance_m", b.distance), ("gait_period_s", b.period), ("rejected", self.rejected),
            ("refused_foreign", sum(lock.refused for lock in self.inputs.locks.values())),
            ("first_stamp_s", math.nan if b.first_stamp is None else b.first_stamp))]
        st.values.append(KeyValue(key="energy_source", value=b.energy_source))
        # In full: the launcher compares it with the loop's last odometry stamp to know the figures are final.
        newest = math.nan if b.newest_stamp is None else b.newest_stamp
        st.values.append(KeyValue(key=topics.MONITOR_CAUGHT_UP, value=repr(newest)))
        if self.measured is not None:
            st.values.append(KeyValue(key="energy_measured_J", value=f"{self.measured.energy:.6g}"))
        if self.guidance.samples:
            g = self.guidance.summary()
            st.values += [KeyValue(key="energy_per_meter_J_m", value=f"{self.guidance.energy_per_meter(b.energy):.6g}"),
                          KeyValue(key="cross_track_rms_m", value=f"{g['cross_track_rms']:.6g}"),
                          KeyValue(key="waypoints_reached", value=str(g["waypoints_reached"]))]
        self.pub_diag.publish(DiagnosticArray(status=[st]))


def main(args=None) -> None:
    """``energy_monitor``: the node, or its --help."""
    ros.answer_help("energy_monitor", SUMMARY, MonitorConfig, args)
    ros.ensure_localhost_discovery()
    ros.run_node(EnergyMonitorNode, args)  # EventsExecutor: keeps up with lockstep (docs/ros.md)


if __name__ == "__main__":
    main()
