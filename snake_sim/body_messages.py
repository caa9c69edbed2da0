"""The robot's body as ROS messages in the ``odom`` frame (REP 105): CM pose, odometry, link poses and
link markers (Foxglove's 3D panel draws them; there is no tf2 on PyPI)."""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray, PoseStamped, Quaternion
from nav_msgs.msg import Odometry
from visualization_msgs.msg import Marker, MarkerArray

from .model import SnakeModel

HEAD_COLOUR, BODY_COLOUR = (0.9, 0.5, 0.1, 1.0), (0.2, 0.5, 0.9, 1.0)
FRAME, CHILD_FRAME = "odom", "base_link"


def set_yaw(q: Quaternion, yaw: float) -> None:
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


class BodyMessages:
    """Pose (CM, heading theta_bar), odometry (forward and sideways velocity, mean link rate), link poses
    and link markers of a state. The messages are built once and refilled by :meth:`update`: at 50 Hz
    building ten markers and poses each time cost the simulator more than its physics."""

    def __init__(self, model: SnakeModel) -> None:
        self.model = model
        self.pose = PoseStamped()
        self.pose.header.frame_id = FRAME
        self.odom = Odometry(child_frame_id=CHILD_FRAME)
        self.odom.header.frame_id = FRAME
        self.odom.pose.pose = self.pose.pose  # shared, as the markers below
        self.links = PoseArray(poses=[Pose() for _ in range(model.n)])
        self.links.header.frame_id = FRAME
        self.markers = MarkerArray()
        for i in range(model.n):
            marker = Marker(ns="links", id=i, type=Marker.CUBE, action=Marker.ADD)
            # Shared, not copied: a message field holds the object it is given, so each marker follows
            # its link's pose and the links' stamp with no work per update.
            marker.header = self.links.header
            marker.pose = self.links.poses[i]
            marker.scale.x, marker.scale.y, marker.scale.z = 2 * model.params.l * 0.95, 0.06, 0.06
            marker.color.r, marker.color.g, marker.color.b, marker.color.a = (
                HEAD_COLOUR if i == model.n - 1 else BODY_COLOUR)
            self.markers.markers.append(marker)

    def update(self, x: np.ndarray, stamp: Time) -> tuple[PoseStamped, Odometry, PoseArray, MarkerArray]:
        model = self.model
        theta, p, thd, pd = model.split(x)
        heading = model.heading(x)
        pose = self.pose.pose
        pose.position.x, pose.position.y = float(p[0]), float(p[1])
        set_yaw(pose.orientation, heading)
        self.pose.header.stamp = self.odom.header.stamp = self.links.header.stamp = stamp
        twist = self.odom.twist.twist
        twist.linear.x = model.forward_velocity(x)
        twist.linear.y = float(-pd[0] * math.sin(heading) + pd[1] * math.cos(heading))
        twist.angular.z = float(np.mean(thd))
        X, Y = model.link_positions(x)
        for i, link in enumerate(self.links.poses):
            link.position.x, link.position.y = float(X[i]), float(Y[i])
            set_yaw(link.orientation, float(theta[i]))
        return self.pose, self.odom, self.links, self.markers
