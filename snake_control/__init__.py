"""What the robot is told to do: the general sinusoidal gait (eq. 19), the joint PD law (eq. 20), the
controller that combines them, and the controller node.

    from snake_control import Gait, JointPD, GaitController
    controller = GaitController(Gait.from_degrees(10, 20, 70, 20), JointPD.create(9))
"""

from snake_control.controller import GaitController
from snake_control.gait import GAIT_SHAPES, Gait, GaitError
from snake_control.pd import FEEDFORWARDS, ControllerError, JointPD

__all__ = ["FEEDFORWARDS", "GAIT_SHAPES", "ControllerError", "Gait", "GaitController", "GaitError", "JointPD"]
