"""The paper's robot and a gait controller for it, as most tests build them."""

from __future__ import annotations

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.pd import JointPD
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset


def make(n: int = 10, alpha: float = 20.0, omega: float = 70.0, delta: float = 20.0, shape: str = "lateral_undulation",
         preset: str = "paper", current=(0.0, 0.0), feedforward: str = "acceleration"
         ) -> tuple[SnakeModel, GaitController]:
    """A robot of ``n`` links from ``preset`` and a controller running the gait (angles in degrees)."""
    model = SnakeModel(load_preset(preset, n=n, current=current))
    gait = Gait.from_degrees(n, alpha, omega, delta, shape=shape)
    ctrl = GaitController(gait, JointPD.create(n - 1, feedforward=feedforward))
    return model, ctrl
