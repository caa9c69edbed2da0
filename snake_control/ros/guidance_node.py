"""``guidance`` node: LOS / integral-LOS path following through the controller's joint offset.

Subscribes /snake/odom (CM position; heading theta_bar as the yaw) and /snake/path (nav_msgs/Path,
replaces the waypoints), publishes /snake/joint_offset (std_msgs/Float64, rad), which the controller
adds to its joint references, the same offset stamped with the odometry it answers on
/snake/joint_offset_stamped (sensor_msgs/JointState, one entry "joint_offset": what a lockstep
controller waits for, so a swim through the nodes is deterministic), and /snake/guidance
(diagnostic_msgs/DiagnosticArray: cross-track error, heading and its reference, active segment,
waypoints reached, the ILOS integral, complete).
The laws are :mod:`snake_control.guidance`; this node converts messages and calls them.

Parameters: ``path_file`` (a path YAML, docs/guidance.md) or ``waypoints`` ([x0, y0, x1, y1, ...], m) with
``guidance`` (los | ilos), ``lookahead``, ``sigma``, ``acceptance_radius``, ``heading_gain`` and
``max_offset`` (rad), ``max_rate`` (rad/s); a path file's values win. ``pause_on_complete`` (swim
--path sets it) pauses the simulator at the odometry that completes the path, before answering it.
Replaceable by any node that publishes /snake/joint_offset.
"""

from __future__ import annotations

import math
import time

import yaml
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import SetBool

from snake_control.guidance import GuidanceError, PathFollower, PathSpec
from snake_control.guidance_config import GuidanceConfig
from snake_sim import stamps, topics
from snake_sim.node_params import check_ranges
from snake_sim.ros import interface as ros

RESEND_AFTER = 0.2  # s without odometry after which the last stamped answer is sent again
SUMMARY = ("LOS / integral-LOS path following: answers each /snake/odom with a joint offset on "
           "/snake/joint_offset and /snake/joint_offset_stamped, and its status on /snake/guidance.")


def yaw(q) -> float:
    """The heading (rad) of a planar orientation quaternion."""
    return 2.0 * math.atan2(q.z, q.w)


class GuidanceNode(Node):
    """LOS or integral-LOS guidance: a joint offset for each odometry, from the path it follows."""
    def __init__(self, **kwargs) -> None:
        super().__init__("guidance", **kwargs)
        config = GuidanceConfig(**ros.declare_fields(self, GuidanceConfig))
        check_ranges(config)
        try:
            self.spec = config.path()
        except (OSError, UnicodeDecodeError, yaml.YAMLError, GuidanceError, TypeError, ValueError,
                AttributeError) as exc:
            raise ValueError(f"guidance path: {' '.join(str(exc).split())}") from None
        self.follower = PathFollower(self.spec)
        self.pub_offset = self.create_publisher(Float64, topics.JOINT_OFFSET, ros.QOS_DEEP)
        self.pub_offset_stamped = self.create_publisher(JointState, topics.JOINT_OFFSET_STAMPED, ros.QOS_DEEP)
        self.pub_status = self.create_publisher(DiagnosticArray, topics.GUIDANCE, ros.QOS_DEEP)
        self.inputs = ros.TrustedInputs(self)  # the simulator's odometry only: a stray one is refused
        self.inputs.subscribe(Odometry, topics.ODOM, self.on_odom, ros.QOS_DEEP)
        self.create_timer(1.0, self.inputs.problems)
        self.create_subscription(PathMsg, topics.PATH, self.on_path, ros.QOS_LATCHED)
        self.offset_msg = Float64()
        self.offset_stamped_msg = JointState(name=[topics.JOINT_OFFSET_NAME], position=[0.0])
        self.answered_at: float | None = None  # wall time of the last stamped answer
        self.create_timer(RESEND_AFTER, self.resend_answer)
        # With pause_on_complete the simulator is paused at the odometry that completes the path before
        # that odometry is answered: a lockstep controller holds the next state until the answer, so the
        # swim ends exactly there (what path_swim reports), however late anyone else hears of it.
        self.pause_on_complete = config.pause_on_complete
        self.pause_client = self.create_client(SetBool, topics.SIMULATOR_PAUSE) if self.pause_on_complete else None
        self.pause_requested = False
        self.get_logger().info(f"guidance: {self.spec.guidance}, {len(self.spec.waypoints)} waypoints, "
                               f"{self.spec.length:.3f} m")

    def on_path(self, msg: PathMsg) -> None:
        """A new path (nav_msgs/Path): its waypoints replace the current ones."""
        points = tuple((p.pose.position.x, p.pose.position.y) for p in msg.poses)
        try:
            spec = PathSpec(points, self.spec.guidance, self.spec.lookahead, self.spec.sigma,
                            self.spec.acceptance_radius, self.spec.heading_gain, self.spec.max_offset,
                            self.spec.max_rate)
        except GuidanceError as exc:
            self.get_logger().warn(f"rejected path on {topics.PATH}: {exc}")
            return
        self.spec = spec
        self.follower = PathFollower(spec, last_t=self.follower.last_t)
        self.get_logger().info(f"new path: {len(spec.waypoints)} waypoints, {spec.length:.3f} m")

    def on_odom(self, msg: Odometry) -> None:
        """An odometry: the guidance's joint offset for its stamp, and the path's progress."""
        p = msg.pose.pose.position
        if not all(math.isfinite(v) for v in (p.x, p.y)):
            self.get_logger().warn("rejected odometry with a non-finite position", throttle_duration_sec=1.0)
            return
        state = self.follower.update(stamps.stamp_seconds(msg.header.stamp), (p.x, p.y), yaw(msg.pose.pose.orientation))
        if state.complete and self.pause_client is not None and not self.pause_requested:
            self.pause_requested = True
            if self.pause_client.service_is_ready():
                future = self.pause_client.call_async(SetBool.Request(data=True))
                future.add_done_callback(lambda _f, stamp=msg.header.stamp, offset=state.offset:
                                         self.answer(stamp, offset))
            else:
                self.get_logger().warn("path complete but no /simulator/pause service: not pausing")
                self.answer(msg.header.stamp, state.offset)
        else:
            self.answer(msg.header.stamp, state.offset)
        status = DiagnosticStatus(level=DiagnosticStatus.OK, name="guidance", hardware_id="underwater_snake",
                                  message="path complete" if state.complete else f"segment {state.segment}")
        status.values = [KeyValue(key=k, value=f"{v:.6g}" if isinstance(v, float) else str(v)) for k, v in (
            ("cross_track_error", state.cross_track), ("along_track", state.along_track),
            ("heading", state.heading), ("heading_reference", state.heading_reference),
            ("joint_offset", state.offset), ("integral", state.integral), ("segment", state.segment),
            ("waypoints_reached", state.waypoints_reached), ("path_length", self.spec.length),
            ("complete", state.complete))]
        out = DiagnosticArray(status=[status])
        out.header.stamp = msg.header.stamp
        self.pub_status.publish(out)

    def answer(self, stamp, offset: float) -> None:
        """The joint offset answering the odometry stamped ``stamp``, on both offset topics."""
        self.offset_msg.data = float(offset)
        self.pub_offset.publish(self.offset_msg)
        self.offset_stamped_msg.header.stamp = stamp
        self.offset_stamped_msg.position = [float(offset)]
        self.pub_offset_stamped.publish(self.offset_stamped_msg)
        self.answered_at = time.monotonic()

    def resend_answer(self) -> None:
        # A lockstep controller holds the swim until this answer arrives; one sent before the
        # controller's subscription was matched here is lost, so a quiet loop gets it again (a repeat
        # of an answer already taken changes nothing).
        """Send the last answer again while the controller waits for it (a match that came late)."""
        if self.answered_at is not None and time.monotonic() - self.answered_at >= RESEND_AFTER:
            self.pub_offset_stamped.publish(self.offset_stamped_msg)
            self.answered_at = time.monotonic()


def main(args=None) -> None:
    """``guidance``: the node, or its --help."""
    ros.answer_help("guidance", SUMMARY, GuidanceConfig, args)
    ros.ensure_localhost_discovery()
    ros.run_node(GuidanceNode, args)


if __name__ == "__main__":
    main()
