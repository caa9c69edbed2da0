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


def yaw_quaternion(yaw: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw))


BodyMessages = tuple[PoseStamped, Odometry, PoseArray, MarkerArray]


def body_messages(model: SnakeModel, x: np.ndarray, stamp: Time) -> BodyMessages:
    """Pose (CM, heading theta_bar), odometry (forward and sideways velocity, mean link rate), link poses
    and markers of state x."""
    theta, p, thd, pd = model.split(x)
    heading = model.heading(x)
    pose = Pose(orientation=yaw_quaternion(heading))
    pose.position.x, pose.position.y = float(p[0]), float(p[1])
    stamped = PoseStamped(pose=pose)
    stamped.header.stamp, stamped.header.frame_id = stamp, FRAME
    odom = Odometry(child_frame_id=CHILD_FRAME)
    odom.header.stamp, odom.header.frame_id = stamp, FRAME
    odom.pose.pose = pose
    odom.twist.twist.linear.x = model.forward_velocity(x)
    odom.twist.twist.linear.y = float(-pd[0] * math.sin(heading) + pd[1] * math.cos(heading))
    odom.twist.twist.angular.z = float(np.mean(thd))
    links, markers = PoseArray(), MarkerArray()
    links.header.stamp, links.header.frame_id = stamp, FRAME
    for i, (X, Y) in enumerate(zip(*model.link_positions(x), strict=True)):
        link = Pose(orientation=yaw_quaternion(float(theta[i])))
        link.position.x, link.position.y = float(X), float(Y)
        links.poses.append(link)
        marker = Marker(ns="links", id=i, type=Marker.CUBE, action=Marker.ADD, pose=link)
        marker.header.stamp, marker.header.frame_id = stamp, FRAME
        marker.scale.x, marker.scale.y, marker.scale.z = 2 * model.params.l * 0.95, 0.06, 0.06
        marker.color.r, marker.color.g, marker.color.b, marker.color.a = (
            HEAD_COLOUR if i == model.n - 1 else BODY_COLOUR)
        markers.markers.append(marker)
    return stamped, odom, links, markers
