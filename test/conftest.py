"""Shared fixtures. Every process that may touch ROS gets LOCALHOST discovery and its own domain."""

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))

import pytest  # noqa: E402

from snake_control.controller import GaitController  # noqa: E402
from snake_control.gait import Gait  # noqa: E402
from snake_control.pd import JointPD  # noqa: E402
from snake_sim.model import SnakeModel  # noqa: E402
from snake_sim.params import load_preset  # noqa: E402


def make(n: int = 10, alpha: float = 20.0, omega: float = 70.0, delta: float = 20.0, shape: str = "lateral_undulation",
         preset: str = "paper", current=(0.0, 0.0), feedforward: str = "acceleration"):
    model = SnakeModel(load_preset(preset, n=n, current=current))
    gait = Gait.from_degrees(n, alpha, omega, delta, shape=shape)
    ctrl = GaitController(gait, JointPD.create(n - 1, feedforward=feedforward))
    return model, ctrl


@pytest.fixture
def paper10():
    return make(10)
