"""Gait (eq. 19) + joint PD (eq. 20): the controller every run uses, continuous or sampled, ROS or not."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from snake_control.gait import Gait
from snake_control.pd import JointPD, initial_joint_state
from snake_sim.physics.servo import JointCommand

Array = NDArray[np.float64]


@dataclass(frozen=True)
class GaitController:
    """The gait's reference and the PD law together: a joint command for each state (eqs. 19-20)."""
    gait: Gait
    pd: JointPD

    def __post_init__(self) -> None:
        if self.pd.joints != self.gait.n - 1:
            raise ValueError(f"PD has {self.pd.joints} joints but the gait has {self.gait.n - 1}")

    def torque(self, t: float, phi: Array, phid: Array) -> Array:
        """u(t) of eq. (20) with the references of eq. (19)."""
        return self.pd.torque(phi, phid, *self.gait.reference(t))

    def command(self, t: float, phi: Array, phid: Array, phase_offset: float = 0.0,
                joint_offset: float = 0.0) -> JointCommand:
        """The command for a period starting at t; phase_offset shifts omega t (phase-continuous retuning);
        joint_offset is added to every joint reference on top of gamma (the heading controller's phi_0)."""
        ref, refd, refdd = self.gait.reference_from_phase(self.gait.omega * t + phase_offset)
        if joint_offset:
            ref = ref + joint_offset
        u = self.pd.torque(phi, phid, ref, refd, refdd)
        return JointCommand(effort=u, position=ref, velocity=refd, kp=self.pd.kp, kd=self.pd.kd)

    def initial_joint_state(self, rates: str = "gait") -> tuple[Array, Array]:
        """Joint angles and rates at t = 0 on the reference (docs/model.md)."""
        ref, refd, _ = self.gait.reference(0.0)
        return initial_joint_state(ref, refd, rates)
