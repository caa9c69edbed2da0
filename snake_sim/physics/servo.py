"""The joint servos' command interface and their impedance law: what a controller sends the robot.

A command for the period [t_k, t_k + dt) carries the controller's torque u_k (eq. 20 at t_k), the
references phi*_k, phid*_k it was computed from and the gains kp, kd. In impedance mode the servo
keeps the PD loop running inside the period,

    u(t) = u_k + kp [(phi*_k + phid*_k tau - phi(t)) - (phi*_k - phi_k)] - kd (phid(t) - phid_k),

with tau the time since the state (phi_k, phid_k) the command answers, so u = u_k at that state.
:func:`impedance_torque` is the one implementation: the numpy steppers call it directly and the
compiled stepper (:mod:`snake_sim.physics.fast`) compiles this same function with numba.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba.extending import register_jitable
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


# Rows of the joint limits array (:func:`joint_limits`) the steppers take: one column per joint.
EFFORT, VELOCITY, ANGLE, STOP_STIFFNESS, STOP_DAMPING = range(5)


def joint_limits(effort: float, velocity: float, angle: float, stop_stiffness: float, stop_damping: float,
                 joints: int) -> Array:
    """The (5, joints) array of a robot's joint limits in the row order above (inf: no limit)."""
    return np.array([[effort], [velocity], [angle], [stop_stiffness], [stop_damping]], float) * np.ones(joints)


@register_jitable
def envelope(effort: float, speed: float) -> tuple[float, float]:
    """(lower, upper) torque a DC motor gives at ``speed`` (joint rate / no-load speed): +-effort at rest,
    falling linearly to 0 at the no-load speed in the direction of motion (and inf * 0 never occurs)."""
    upper = effort if speed <= 0.0 else (effort * (1.0 - speed) if speed < 1.0 else 0.0)
    lower = -effort if speed >= 0.0 else (-effort * (1.0 + speed) if speed > -1.0 else 0.0)
    return lower, upper


@register_jitable
def stop_reaction(phi: float, phid: float, angle: float, stiffness: float, damping: float) -> float:
    """A joint's mechanical stop at +-angle: a spring-damper on the penetration that only ever pushes the
    joint back (it never pulls it into the stop); 0 outside the stop."""
    if phi > angle:
        return min(0.0, -stiffness * (phi - angle) - damping * phid)
    if phi < -angle:
        return max(0.0, -stiffness * (phi + angle) - damping * phid)
    return 0.0


def motor_torque(u: Array, phid: Array, limits: Array) -> Array:
    """The torque a joint motor gives when its servo asks for u at joint rate phid, within its
    :func:`envelope`, so no motor drives its joint past the velocity limit. Applied to every torque the
    integrators evaluate, so the joint work counts what the motor delivered. Plain loops, so that numba
    compiles this very function for the fast path."""
    out = np.empty_like(u)
    for j in range(u.shape[0]):
        lower, upper = envelope(limits[EFFORT, j], phid[j] / limits[VELOCITY, j])
        out[j] = min(max(u[j], lower), upper)
    return out


def motor_gains(demand: Array, phid: Array, limits: Array, kp: Array, kd: Array) -> tuple[Array, Array]:
    """d(motor torque)/d(phi, phid) as servo gains (kp, kd) for the servo's demand at (phi, phid): the
    servo's own where the motor follows it, none where the motor gives its torque limit, and the
    torque-speed line's slope effort / velocity as damping where that cuts the demand. The W-method's
    implicit part needs these, not the servo's: a joint at its limit is not held by its servo, and taking
    the servo's stiffness there would damp its motion that is not damped."""
    kp_motor = np.zeros_like(demand)
    kd_motor = np.zeros_like(demand)
    for j in range(demand.shape[0]):
        speed = phid[j] / limits[VELOCITY, j]
        lower, upper = envelope(limits[EFFORT, j], speed)
        if lower <= demand[j] <= upper:
            kp_motor[j], kd_motor[j] = kp[j], kd[j]
        elif (demand[j] > upper and 0.0 < speed < 1.0) or (demand[j] < lower and -1.0 < speed < 0.0):
            kd_motor[j] = limits[EFFORT, j] / limits[VELOCITY, j]
    return kp_motor, kd_motor


def stop_torque(phi: Array, phid: Array, limits: Array) -> Array:
    """Each joint's :func:`stop_reaction`: a passive part of the structure, so not joint work; the
    W-method takes its stiffness into its implicit part (:func:`stop_gains`)."""
    out = np.empty_like(phi)
    for j in range(phi.shape[0]):
        out[j] = stop_reaction(phi[j], phid[j], limits[ANGLE, j], limits[STOP_STIFFNESS, j], limits[STOP_DAMPING, j])
    return out


def stop_gains(phi: Array, phid: Array, limits: Array, horizon: float) -> tuple[Array, Array]:
    """d(stop torque)/d(phi, phid) as gains (stiffness, damping) for the W-method's implicit part: the
    stop's own where it pushes or where the joint would reach it within ``horizon`` seconds at its rate
    (a stop met within a substep and taken explicitly would throw the light link back), else none."""
    stiffness = np.zeros_like(phi)
    damping = np.zeros_like(phi)
    for j in range(phi.shape[0]):
        angle = limits[ANGLE, j]
        inside = -angle <= phi[j] <= angle
        pushing = stop_reaction(phi[j], phid[j], angle, limits[STOP_STIFFNESS, j], limits[STOP_DAMPING, j]) != 0.0
        if pushing or (inside and abs(phi[j] + horizon * phid[j]) > angle):
            stiffness[j], damping[j] = limits[STOP_STIFFNESS, j], limits[STOP_DAMPING, j]
    return stiffness, damping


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
