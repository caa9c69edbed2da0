"""The robot's body as ROS messages in the ``odom`` frame (REP 105): CM pose, odometry, link poses, link
markers and the TF tree of :mod:`snake_sim.robot.robot_description`."""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, TransformStamped
from nav_msgs.msg import Odometry
from numpy.typing import ArrayLike
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from snake_sim.physics.model import SnakeModel
from snake_sim.robot.robot_description import BASE_FRAME, ODOM_FRAME, frames
from snake_sim.ros.cdr import MessageTemplate

HEAD_COLOUR, BODY_COLOUR = (0.9, 0.5, 0.1, 1.0), (0.2, 0.5, 0.9, 1.0)
FRAME, CHILD_FRAME = ODOM_FRAME, BASE_FRAME
_PLANAR_POSE = ("position.x", "position.y", "orientation.z", "orientation.w")  # the rest stays 0


def planar_poses(x: ArrayLike, y: ArrayLike, yaw: ArrayLike) -> np.ndarray:
    """Rows of (x, y, qz, qw): a pose in the plane, rotated by yaw about z."""
    half = 0.5 * np.asarray(yaw, float)
    return np.column_stack([x, y, np.sin(half), np.cos(half)])


class BodyMessages:
    """Pose (CM, heading theta_bar), odometry (forward and sideways velocity, mean link rate), link poses
    and link markers of a state, as CDR bytes. Each message is laid out once
    (:class:`snake_sim.ros.cdr.MessageTemplate`) and :meth:`update` writes only its numbers and stamps: at
    50 Hz rclpy's conversion of these message objects cost the simulator more than its physics and made
    every 20th realtime tick the late one (docs/ros.md)."""

    def __init__(self, model: SnakeModel) -> None:
        self.model = model
        n = model.n
        pose = PoseStamped()
        pose.header.frame_id = FRAME
        odom = Odometry(child_frame_id=CHILD_FRAME)
        odom.header.frame_id = FRAME
        links = PoseArray(poses=[Pose() for _ in range(n)])
        links.header.frame_id = FRAME
        markers = MarkerArray()
        for i in range(n):
            marker = Marker(ns="links", id=i, type=Marker.CUBE, action=Marker.ADD)
            marker.header.frame_id = FRAME
            marker.pose.orientation.w = 1.0
            marker.scale.x, marker.scale.y, marker.scale.z = 2 * model.params.l * 0.95, 0.06, 0.06
            marker.color.r, marker.color.g, marker.color.b, marker.color.a = (
                HEAD_COLOUR if i == n - 1 else BODY_COLOUR)
            markers.markers.append(marker)
        self.pose, self.odom = MessageTemplate(pose), MessageTemplate(odom)
        self.links, self.markers = MessageTemplate(links), MessageTemplate(markers)
        self._pose_at = [self.pose.index(f"pose.{leaf}") for leaf in _PLANAR_POSE]
        self._odom_at = [self.odom.index(f"pose.pose.{leaf}") for leaf in _PLANAR_POSE] + [
            self.odom.index(f"twist.twist.{leaf}") for leaf in ("linear.x", "linear.y", "angular.z")]
        self._links_at = np.array([[self.links.index(f"poses[{i}].{leaf}") for leaf in _PLANAR_POSE] for i in range(n)])
        self._markers_at = np.array([[self.markers.index(f"markers[{i}].pose.{leaf}") for leaf in _PLANAR_POSE]
                                     for i in range(n)])
        self._pose_stamp, self._odom_stamp, self._links_stamp = (
            t.stamp_offset("header.stamp") for t in (self.pose, self.odom, self.links))
        self._marker_stamps = [self.markers.stamp_offset(f"markers[{i}].header.stamp") for i in range(n)]
        self._link_poses = planar_poses(np.zeros(n), np.zeros(n), np.zeros(n))
        self._stamp_ns = 0
        zero = np.zeros(n)
        tree = frames(zero, zero, zero, (0.0, 0.0), 0.0, model.params.l)
        tf = TFMessage(transforms=[TransformStamped(child_frame_id=t.child) for t in tree])
        for stamped, t in zip(tf.transforms, tree, strict=True):
            stamped.header.frame_id = t.parent
            stamped.transform.rotation.w = 1.0
        self.tf = MessageTemplate(tf)
        self._tf_at = np.array([[self.tf.index(f"transforms[{i}].transform.{leaf}") for leaf in
                                 ("translation.x", "translation.y", "rotation.z", "rotation.w")] for i in range(n + 1)])
        self._tf_stamps = [self.tf.stamp_offset(f"transforms[{i}].header.stamp") for i in range(n + 1)]

    def odometry(self, x: np.ndarray, stamp_ns: int) -> bytes:
        """/snake/odom of state ``x`` at ``stamp_ns``."""
        model = self.model
        _, p, thd, pd = model.split(x)
        heading = model.heading(x)
        lateral = -pd[0] * math.sin(heading) + pd[1] * math.cos(heading)
        self.odom.doubles[self._odom_at] = np.concatenate([planar_poses(p[0], p[1], heading)[0],
                                                           [model.forward_velocity(x), lateral, np.mean(thd)]])
        self.odom.set_stamp(self._odom_stamp, stamp_ns)
        return self.odom.encode()

    def view(self, x: np.ndarray, stamp_ns: int) -> tuple[bytes, bytes]:
        """/snake/pose and /snake/links of state ``x`` at ``stamp_ns``; :meth:`marker_bytes` gives the
        markers of the same state."""
        model = self.model
        theta, p, _, _ = model.split(x)
        self.pose.doubles[self._pose_at] = planar_poses(p[0], p[1], model.heading(x))[0]
        X, Y = model.link_positions(x)
        self._link_poses = planar_poses(X, Y, theta)
        self.links.doubles[self._links_at] = self._link_poses
        self.pose.set_stamp(self._pose_stamp, stamp_ns)
        self.links.set_stamp(self._links_stamp, stamp_ns)
        self._stamp_ns = stamp_ns
        return self.pose.encode(), self.links.encode()

    def transforms(self, x: np.ndarray, stamp_ns: int) -> bytes:
        """/tf of state ``x`` at ``stamp_ns``: the frames of snake_sim.robot.robot_description."""
        model = self.model
        theta, p, _, _ = model.split(x)
        X, Y = model.link_positions(x)
        tree = frames(theta, X, Y, p, model.heading(x), model.params.l)
        self.tf.doubles[self._tf_at] = planar_poses(*np.array([(t.x, t.y, t.yaw) for t in tree]).T)
        for offset in self._tf_stamps:
            self.tf.set_stamp(offset, stamp_ns)
        return self.tf.encode()

    def marker_bytes(self) -> bytes:
        """/snake/markers: a box per link at the pose of the last :meth:`view` (the head in orange)."""
        self.markers.doubles[self._markers_at] = self._link_poses
        for offset in self._marker_stamps:
            self.markers.set_stamp(offset, self._stamp_ns)
        return self.markers.encode()
