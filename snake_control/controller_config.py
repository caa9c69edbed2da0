"""The controller node's parameters (SI, the names of its ROS parameters), without ROS."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from snake_control.gait import GAIT_FAMILIES
from snake_control.guidance import JOINT_OFFSET_RATE
from snake_control.pd import FEEDFORWARDS
from snake_sim import defaults
from snake_sim.node_params import param

# The parameters that define the gait and the PD law: they may change at runtime (phase-continuously).
GAIT_KEYS = ("gait", "envelope", "alpha", "omega", "delta", "gamma", "kp", "kd", "feedforward")


@dataclass(frozen=True)
class ControllerConfig:
    """The controller node's parameters; each field is one ROS parameter."""
    n: int = param(defaults.N_LINKS, "number of links", low=2, high=defaults.MAX_LINKS)
    gait: str = param(defaults.GAIT, "gait family (eq. 19)", choices=GAIT_FAMILIES, runtime=True)
    envelope: Sequence[float] = param((1.0, 1.0), "amplitude envelope [tail, head] for gait: envelope",
                                      runtime=True)
    alpha: float = param(defaults.ALPHA, "gait amplitude alpha (eq. 19)", "rad", low=-math.pi, high=math.pi,
                         runtime=True)
    omega: float = param(defaults.OMEGA, "gait frequency omega (eq. 19)", "rad/s", low=0, low_open=True,
                         high=100.0, runtime=True)
    delta: float = param(defaults.DELTA, "phase offset between neighbouring joints delta (eq. 19)", "rad",
                         low=-2 * math.pi, high=2 * math.pi, runtime=True)
    gamma: float = param(defaults.GAMMA, "joint offset gamma (eq. 19)", "rad", low=-math.pi / 2, high=math.pi / 2,
                         runtime=True)
    kp: float = param(defaults.KP, "proportional gain k_p (eq. 20): one value, or one per joint", "N m/rad",
                      low=0, low_open=True, runtime=True, per_joint=True)
    kd: float = param(defaults.KD, "derivative gain k_d (eq. 20): one value, or one per joint", "N m s/rad",
                      low=0, low_open=True, runtime=True, per_joint=True)
    feedforward: str = param(defaults.FEEDFORWARD, "PD feedforward: phidd* (acceleration, the authors' law), "
                             "the printed phid* (velocity) or none", choices=FEEDFORWARDS, runtime=True)
    reference_decimation: int = param(defaults.TOPIC_DECIMATION, "/snake/joint_reference with every k-th state",
                                      low=1)
    joint_offset_rate: float = param(JOINT_OFFSET_RATE, "largest rate of change of the joint offset phi_0",
                                     "rad/s", low=0, low_open=True)
    joint_offset_sync_period: float = param(0.0, "lockstep: odometry period whose stamped joint offsets the "
                                            "controller waits for; 0: apply offsets as they arrive", "s", low=0)
    joint_offset_wait: float = param(2.0, "wall time a held state waits for its stamped joint offset before the "
                                     "controller gives up waiting (with an error)", "s", low=0, low_open=True)

    def gait_values(self) -> dict:
        """The gait and PD parameters as gait_from_parameters and JointPD.create take them."""
        return {k: (list(v) if isinstance(v := getattr(self, k), tuple) else v) for k in GAIT_KEYS}
