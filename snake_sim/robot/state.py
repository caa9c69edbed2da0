"""The layout of the state vector x = [theta (n), p_CM (2), thetadot (n), pdot_CM (2)] (eq. 18).

Every piece of code that slices a state uses this module: :class:`StateLayout` in numpy code, and
:func:`offsets` (plain integers, so numba compiles it too) in the compiled code. The closed-loop
swims append two integrated quantities, the joint work E and the forward distance s
(:attr:`StateLayout.energy`, :attr:`StateLayout.distance`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def offsets(n: int) -> tuple[int, int, int, int]:
    """Start of p_CM, of thetadot and of pdot_CM, and the state size, for n links (theta starts at 0)."""
    return n, n + 2, 2 * n + 2, 2 * n + 4


@dataclass(frozen=True)
class StateLayout:
    """Named slices of the state of an n-link robot."""

    n: int

    @property
    def size(self) -> int:
        """The length of the state vector, 2n + 4."""
        return offsets(self.n)[3]

    @property
    def theta(self) -> slice:
        """Link angles (n)."""
        return slice(0, self.n)

    @property
    def position(self) -> slice:
        """Centre of mass p_CM = (p_x, p_y)."""
        p, rates, _, _ = offsets(self.n)
        return slice(p, rates)

    @property
    def coordinates(self) -> slice:
        """theta and p_CM: the generalized coordinates q (their rates follow at the same distance)."""
        return slice(0, offsets(self.n)[1])

    @property
    def theta_dot(self) -> slice:
        """Link angular rates (n)."""
        _, rates, velocity, _ = offsets(self.n)
        return slice(rates, velocity)

    @property
    def velocity(self) -> slice:
        """CM velocity pdot_CM."""
        _, _, velocity, size = offsets(self.n)
        return slice(velocity, size)

    @property
    def rates(self) -> slice:
        """thetadot and pdot_CM: the generalized velocities qdot."""
        _, rates, _, size = offsets(self.n)
        return slice(rates, size)

    @property
    def energy(self) -> int:
        """Index of the integrated joint work E in a closed-loop swim's augmented state."""
        return self.size

    @property
    def distance(self) -> int:
        """Index of the integrated forward distance s in a closed-loop swim's augmented state."""
        return self.size + 1

    def split(self, x: Array) -> tuple[Array, Array, Array, Array]:
        """(theta, p_CM, thetadot, pdot_CM) as views of x (works on the last axis of a trajectory too)."""
        return x[..., self.theta], x[..., self.position], x[..., self.theta_dot], x[..., self.velocity]

    def assemble(self, theta: Array, position: Array, theta_dot: Array, velocity: Array) -> Array:
        """A state vector from its parts."""
        out = np.empty(self.size)
        out[self.theta], out[self.position], out[self.theta_dot], out[self.velocity] = (
            theta, position, theta_dot, velocity)
        return out
