"""Joint commands as ros2_control's topic-based hardware interface sends them, read without ROS.

``topic_based_ros2_control/TopicBasedSystem`` (and ros-controls' topic_based_hardware_interfaces)
publishes, every controller-manager cycle, a sensor_msgs/JointState on its commands topic: ``name`` is
every joint of the ``<ros2_control>`` block, and ``position``, ``velocity``, ``effort`` are filled for
the command interfaces the joints declare (each array empty or one value per name). This reader keeps
the robot's current targets and folds each message into them the way a joint module would take it:

- joints are matched by name, in any order; a joint the message leaves out keeps its target;
- a name that is not one of the robot's joints is ignored (as the plugin ignores unknown names in the
  states it reads) and reported once;
- a message whose arrays do not match its names (the plugin fills an array only for joints that have
  that interface, so mixed interfaces misalign it), or that holds NaN or inf, is refused whole.

The targets go to the joint servos as a :class:`~snake_sim.physics.servo.ServoSetpoint`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from snake_sim.arrays import Floats
from snake_sim.physics.servo import ServoSetpoint

COMMAND_INTERFACES = ("position", "velocity", "effort")


class CommandRefused(ValueError):
    """A whole command message refused, with the reason."""


class TopicCommands:
    """The robot's joint targets, folded from ros2_control's topic-based commands."""
    def __init__(self, joint_names: Sequence[str]) -> None:
        self.joint_names = list(joint_names)
        self.index = {name: i for i, name in enumerate(self.joint_names)}
        joints = len(self.joint_names)
        self.position = np.full(joints, math.nan)
        self.velocity = np.full(joints, math.nan)
        self.effort = np.zeros(joints)
        self.unknown_reported: set[str] = set()
        self.received = 0

    def update(self, names: Sequence[str], position: Floats, velocity: Floats,
               effort: Floats) -> list[str]:
        """Fold one command message into the targets; the names seen for the first time that are not
        joints of this robot (to log once). CommandRefused if the message cannot be read."""
        names = list(names)
        arrays = {}
        for field, given in zip(COMMAND_INTERFACES, (position, velocity, effort), strict=True):
            values = np.asarray(given, float)
            if values.size not in (0, len(names)):
                raise CommandRefused(f"{field} has {values.size} values for {len(names)} names (give one per "
                                     "name, or none)")
            if not np.all(np.isfinite(values)):
                raise CommandRefused(f"{field} holds NaN or inf")
            arrays[field] = values
        if len(set(names)) != len(names):
            raise CommandRefused("a joint is named twice")
        new_unknown = [n for n in names if n not in self.index and n not in self.unknown_reported]
        self.unknown_reported.update(new_unknown)
        rows = [(k, self.index[n]) for k, n in enumerate(names) if n in self.index]
        for k, j in rows:
            if arrays["position"].size:
                self.position[j] = arrays["position"][k]
            if arrays["velocity"].size:
                self.velocity[j] = arrays["velocity"][k]
            if arrays["effort"].size:
                self.effort[j] = arrays["effort"][k]
        self.received += 1
        return new_unknown

    def setpoint(self, kp: np.ndarray, kd: np.ndarray, kv: np.ndarray) -> ServoSetpoint:
        """The targets for the joint servos with the module's gains (position kp, kd; velocity kv)."""
        return ServoSetpoint(position=self.position.copy(), velocity=self.velocity.copy(), effort=self.effort.copy(),
                             kp=np.asarray(kp, float), kd=np.asarray(kd, float), kv=np.asarray(kv, float))
