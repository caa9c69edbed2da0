"""The robot's frames and its URDF, ROS-free: what the simulator publishes on /tf and /robot_description.

Frames (REP 103/105): ``odom`` is the world; ``base_link`` sits at the centre of mass with the heading
theta_bar (the mean link angle, eq. 1), as /snake/odom reports it. ``link_i`` (i = 1 at the tail ... n at
the head) sits at link i's tail end with x along the link, so that each joint of the URDF is a plain
revolute joint: ``joint_i`` joins link_i (parent) and link_i+1 (child) at link_i's head end, 2l along
its x, about -z, because the model's joint angle is phi_i = theta_i - theta_i+1 (phi = D theta). A
link's centre of mass is at x = l in its frame. The tree is odom -> base_link -> link_1 -> ... -> link_n.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from snake_sim import defaults
from snake_sim.robot.params import RobotParams

ODOM_FRAME, BASE_FRAME = "odom", "base_link"
WATER_DENSITY = 1000.0  # kg/m^3: the paper's robot is neutrally buoyant, which sets a link's radius
# URDF requires effort and velocity limits on a revolute joint: a robot file without them gets bounds
# no swim of the paper reaches.
JOINT_EFFORT_LIMIT = 100.0  # N m: the URDF's effort limit when the robot file sets none
JOINT_VELOCITY_LIMIT = 50.0  # rad/s: likewise


def link_names(n: int) -> list[str]:
    """The URDF's link names, link_1 (tail) to link_n (head)."""
    return [f"link_{i}" for i in range(1, n + 1)]


def joint_names(n: int) -> list[str]:
    """joint_1 .. joint_{n-1}, as in /joint_states; joint i sits between link i and link i+1 (joint 1 at
    the tail)."""
    return [f"joint_{i}" for i in range(1, n)]


class PlanarTransform(NamedTuple):
    """One transform of /tf in the plane: parent, child, position and yaw."""
    parent: str
    child: str
    x: float
    y: float
    yaw: float


def relative(parent: tuple[float, float, float], child: tuple[float, float, float]) -> tuple[float, float, float]:
    """The child's planar pose (x, y, yaw) in the parent's frame."""
    px, py, pyaw = parent
    cx, cy, cyaw = child
    c, s = math.cos(pyaw), math.sin(pyaw)
    dx, dy = cx - px, cy - py
    return c * dx + s * dy, -s * dx + c * dy, cyaw - pyaw


def frames(theta: np.ndarray, link_x: np.ndarray, link_y: np.ndarray, cm: np.ndarray | tuple[float, float],
           heading: float, l: float) -> list[PlanarTransform]:  # noqa: E741 - the paper's symbol
    """The tree's transforms of one state: odom -> base_link -> link_1 -> ... -> link_n. ``link_x``,
    ``link_y`` are the links' centres of mass (m), ``theta`` their angles (rad), ``cm`` and ``heading`` the
    robot's CM and theta_bar."""
    n = len(theta)
    names = link_names(n)
    base = (float(cm[0]), float(cm[1]), float(heading))
    tail = (float(link_x[0] - l * math.cos(theta[0])), float(link_y[0] - l * math.sin(theta[0])), float(theta[0]))
    out = [PlanarTransform(ODOM_FRAME, BASE_FRAME, *base), PlanarTransform(BASE_FRAME, names[0], *relative(base, tail))]
    out += [PlanarTransform(names[i], names[i + 1], 2.0 * l, 0.0, float(theta[i + 1] - theta[i]))
            for i in range(n - 1)]
    return out


def link_radius(params: RobotParams) -> float:
    """The radius of a neutrally buoyant cylinder of the link's mass and length 2l (m)."""
    return math.sqrt(params.m / (WATER_DENSITY * math.pi * 2.0 * params.l))


class TopicBasedHardware(NamedTuple):
    """The ``<ros2_control>`` block's settings: topic_based_ros2_control's topics and the command
    interface every joint declares (each joint also states position, velocity and effort)."""

    joint_commands_topic: str = "/robot_joint_commands"
    joint_states_topic: str = "/robot_joint_states"
    command_interface: str = "position"


def ros2_control_block(n: int, hardware: TopicBasedHardware, name: str = "underwater_snake") -> list[str]:
    """URDF lines for ros2_control's controller manager on this simulator (or on a real robot that speaks
    the same topics). trigger_joint_command_threshold -1: the plugin then sends a command every cycle,
    which a lockstep simulator needs to advance (by default it skips commands within 1e-5 rad of the
    state)."""
    lines = [f'  <ros2_control name="{name}" type="system">',
             '    <hardware>',
             '      <plugin>topic_based_ros2_control/TopicBasedSystem</plugin>',
             f'      <param name="joint_commands_topic">{hardware.joint_commands_topic}</param>',
             f'      <param name="joint_states_topic">{hardware.joint_states_topic}</param>',
             '      <param name="trigger_joint_command_threshold">-1</param>',
             '    </hardware>']
    for joint in joint_names(n):
        lines += [f'    <joint name="{joint}">',
                  f'      <command_interface name="{hardware.command_interface}"/>',
                  '      <state_interface name="position"><param name="initial_value">0.0</param></state_interface>',
                  '      <state_interface name="velocity"/>',
                  '      <state_interface name="effort"/>',
                  '    </joint>']
    return [*lines, '  </ros2_control>']


def urdf(params: RobotParams, joint_limit_deg: float = defaults.JOINT_LIMIT_DEG, name: str = "underwater_snake",
         hardware: TopicBasedHardware | None = TopicBasedHardware()) -> str:
    """A URDF of the robot: n cylinder links (length 2l, mass m, the model's J about z) in a chain of
    n - 1 revolute joints about -z named as in /joint_states, with the robot file's joint limits (the angle
    stop, else ``joint_limit_deg``, the gait's limit), and (unless ``hardware`` is None) the
    ``<ros2_control>`` block for the topic-based interface."""
    n, l, m = params.n, params.l, params.m  # noqa: E741 - the paper's symbol
    r = link_radius(params)
    ixx = 0.5 * m * r * r
    iyy = m * (3.0 * r * r + (2.0 * l) ** 2) / 12.0
    limit = params.angle_limit if math.isfinite(params.angle_limit) else math.radians(joint_limit_deg)
    effort = params.effort_limit if math.isfinite(params.effort_limit) else JOINT_EFFORT_LIMIT
    velocity = params.velocity_limit if math.isfinite(params.velocity_limit) else JOINT_VELOCITY_LIMIT
    lines = ['<?xml version="1.0"?>', f'<robot name="{name}">',
             '  <material name="body"><color rgba="0.2 0.5 0.9 1"/></material>',
             '  <material name="head"><color rgba="0.9 0.5 0.1 1"/></material>']
    for i, link in enumerate(link_names(n)):
        shape = (f'<origin xyz="{l!r} 0 0" rpy="0 {math.pi / 2!r} 0"/>'
                 f'<geometry><cylinder radius="{r!r}" length="{2 * l!r}"/></geometry>')
        lines += [f'  <link name="{link}">',
                  f'    <visual>{shape}<material name="{"head" if i == n - 1 else "body"}"/></visual>',
                  f'    <collision>{shape}</collision>',
                  f'    <inertial><origin xyz="{l!r} 0 0"/><mass value="{m!r}"/>'
                  f'<inertia ixx="{ixx!r}" ixy="0" ixz="0" iyy="{iyy!r}" iyz="0" izz="{params.J!r}"/></inertial>',
                  '  </link>']
    for i, joint in enumerate(joint_names(n)):
        lines += [f'  <joint name="{joint}" type="revolute">',
                  f'    <parent link="link_{i + 1}"/><child link="link_{i + 2}"/>',
                  f'    <origin xyz="{2 * l!r} 0 0" rpy="0 0 0"/><axis xyz="0 0 -1"/>',
                  f'    <limit lower="{-limit!r}" upper="{limit!r}" effort="{effort!r}" '
                  f'velocity="{velocity!r}"/>',
                  '  </joint>']
    if hardware is not None:
        lines += ros2_control_block(n, hardware, name)
    return "\n".join([*lines, "</robot>", ""])
