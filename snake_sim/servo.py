"""The joint servos' command interface and their impedance law: what a controller sends the robot.

A command for the period [t_k, t_k + dt) carries the controller's torque u_k (eq. 20 at t_k), the
references phi*_k, phid*_k it was computed from and the gains kp, kd. In impedance mode the servo
keeps the PD loop running inside the period,

    u(t) = u_k + kp [(phi*_k + phid*_k tau - phi(t)) - (phi*_k - phi_k)] - kd (phid(t) - phid_k),

with tau the time since the state (phi_k, phid_k) the command answers, so u = u_k at that state.
:func:`impedance_torque` is the one implementation: the numpy steppers call it directly and the
compiled stepper (:mod:`snake_sim.fast`) compiles this same function with numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class JointCommand:
    """What the controller sends for one control period: the eq. (20) torque at its start, the
    references it was computed from, and the gains a joint servo needs to keep the PD loop running."""

    effort: Array  # u_k, N m
    position: Array  # phi*_k, rad
    velocity: Array  # phid*_k, rad/s
    kp: Array
    kd: Array

    @classmethod
    def pure_torque(cls, effort: Array) -> JointCommand:
        """A torque held over the period with no servo correction (ros2_control's effort interface)."""
        zeros = np.zeros_like(effort, dtype=float)
        return cls(effort=np.asarray(effort, float), position=zeros, velocity=zeros, kp=zeros, kd=zeros)


@dataclass(frozen=True)
class CommandAnchor:
    """The state a late command answers: its joint angles and rates, ``age`` seconds ago."""

    age: float
    phi: Array
    phid: Array


def impedance_torque(effort: Array, position: Array, velocity: Array, kp: Array, kd: Array, tau: float,
                     phi: Array, phid: Array, phi_k: Array, phid_k: Array) -> Array:
    """u(tau) of the impedance servo (module docstring); written in plain array arithmetic so that
    numba compiles this very function for the fast path."""
    return effort + kp * ((position + velocity * tau - phi) - (position - phi_k)) - kd * (phid - phid_k)


def saturate(u: Array, limit: Array) -> Array:
    """The torque a joint module can give: u clipped to +-limit (inf: no limit). Applied to every torque
    the integrators evaluate, so the joint work counts what the motor delivered; the numpy steppers
    call it and numba compiles it for the fast path."""
    return np.minimum(np.maximum(u, -limit), limit)


@dataclass(frozen=True)
class ServoSetpoint:
    """A ros2_control-style joint target, held until the next one: per joint a position (through the
    joint module's PD servo kp, kd), else a velocity (through its velocity loop kv), else a torque;
    NaN marks a target the joint does not have. ``effort`` is added as feedforward to the first two."""

    position: Array  # rad, NaN: none
    velocity: Array  # rad/s, NaN: none
    effort: Array  # N m (0: none)
    kp: Array
    kd: Array
    kv: Array

    def at(self, phi_k: Array, phid_k: Array) -> JointCommand:
        """The period's command from the state (phi_k, phid_k): the impedance law (module docstring) then
        gives u = effort + kp (phi* + phid* tau - phi) + kd (phid* - phid) for a position joint,
        effort + kv (phid* - phid) for a velocity joint and effort for a torque joint."""
        has_position, has_velocity = np.isfinite(self.position), np.isfinite(self.velocity)
        position = np.where(has_position, self.position, 0.0)
        velocity = np.where(has_velocity, self.velocity, 0.0)
        kp = np.where(has_position, self.kp, 0.0)
        kd = np.where(has_position, self.kd, np.where(has_velocity, self.kv, 0.0))
        effort = self.effort + kp * (position - phi_k) + kd * (velocity - phid_k)
        return JointCommand(effort=effort, position=position, velocity=velocity, kp=kp, kd=kd)
