"""Joint PD controller, paper eq. (20), and the initial state that starts on the gait."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from snake_sim import defaults

Array = NDArray[np.float64]
Feedforward = Literal["acceleration", "velocity", "none"]
FEEDFORWARDS: tuple[str, ...] = ("acceleration", "velocity", "none")


class ControllerError(ValueError):
    """An impossible controller parameter."""


def per_joint(name: str, value: ArrayLike, joints: int, positive: bool = True) -> Array:
    """A scalar or per-joint gain as a validated (joints,) array."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(joints, float(arr))
    if arr.shape != (joints,):
        raise ControllerError(f"{name} must be a scalar or {joints} values (one per joint), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ControllerError(f"{name} must be finite, got {arr.tolist()}")
    if positive and np.any(arr <= 0.0):
        raise ControllerError(f"{name} must be > 0 for every joint (eq. 20), got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class JointPD:
    """u = ff + kp (phi* - phi) + kd (phid* - phid), eq. (20).

    feedforward: "acceleration" uses phidd* (the authors' intended law, default), "velocity" the
    printed phid* (a typo, see docs/model.md), "none" no feedforward.
    """

    kp: Array
    kd: Array
    feedforward: Feedforward = "acceleration"

    @classmethod
    def create(cls, joints: int, kp: ArrayLike = defaults.KP, kd: ArrayLike = defaults.KD,
               feedforward: str = defaults.FEEDFORWARD) -> JointPD:
        """A PD law for ``joints`` joints, the gains one value or one per joint; ControllerError if impossible."""
        if feedforward not in FEEDFORWARDS:
            raise ControllerError(f"feedforward must be one of {', '.join(FEEDFORWARDS)}, got {feedforward!r}")
        return cls(kp=per_joint("kp", kp, joints), kd=per_joint("kd", kd, joints), feedforward=feedforward)  # type: ignore[arg-type]

    @property
    def joints(self) -> int:
        """The number of joints the law drives."""
        return int(self.kp.shape[0])

    def feedforward_term(self, phid_ref: Array, phidd_ref: Array) -> Array | float:
        """The feedforward of eq. (20): the reference acceleration, the printed velocity, or none."""
        if self.feedforward == "acceleration":
            return phidd_ref
        if self.feedforward == "velocity":
            return phid_ref
        return 0.0

    def torque(self, phi: Array, phid: Array, phi_ref: Array, phid_ref: Array, phidd_ref: Array) -> Array:
        """Eq. (20)."""
        return self.feedforward_term(phid_ref, phidd_ref) + self.kp * (phi_ref - phi) + self.kd * (phid_ref - phid)


def initial_joint_state(phi_ref0: Array, phid_ref0: Array, rates: str = "gait") -> tuple[Array, Array]:
    """Joint angles/rates at t = 0: on the gait reference; rates "gait" (phid*(0)) or "zero"."""
    if rates not in ("gait", "zero"):
        raise ControllerError(f"initial rates must be 'gait' or 'zero', got {rates!r}")
    phid0 = np.asarray(phid_ref0, float) if rates == "gait" else np.zeros_like(phid_ref0, dtype=float)
    return np.asarray(phi_ref0, float).copy(), phid0.copy()

