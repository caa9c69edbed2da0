"""General sinusoidal gait, paper eq. (19): phi*_i(t) = alpha g(i, n) sin(omega t + (i-1) delta) + gamma."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Union

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
ScalingFunction = Callable[[int, int], float]
GaitShape = Union[str, ScalingFunction]

GAIT_SHAPES = ("lateral_undulation", "eel_like")
GAIT_FAMILIES = (*GAIT_SHAPES, "envelope")  # what a params file's ``gait`` may name


class GaitError(ValueError):
    """An impossible gait parameter."""


def lateral_undulation(i: int, n: int) -> float:
    """g(i, n) = 1."""
    return 1.0


def eel_like(i: int, n: int) -> float:
    """g(i, n) = (n - i) / (n + 1): largest amplitude at joint 1, the tail."""
    return (n - i) / (n + 1)


_SHAPES: dict[str, ScalingFunction] = {"lateral_undulation": lateral_undulation, "eel_like": eel_like}


@dataclass(frozen=True)
class LinearEnvelope:
    """g(i, n) linear in the joint index, ``tail`` at joint 1 and ``head`` at joint n - 1: a family of
    motion patterns between the paper's two (lateral undulation is (1, 1); eel-like motion,
    g = (n - i) / (n + 1), is ((n - 1) / (n + 1), 1 / (n + 1)))."""

    tail: float
    head: float

    def __post_init__(self) -> None:
        for key in ("tail", "head"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) or not math.isfinite(v):
                raise GaitError(f"envelope {key} must be a finite number, got {v!r}")
            object.__setattr__(self, key, float(v))

    def __call__(self, i: int, n: int) -> float:
        """The amplitude scale g(i, n) of joint i of n links: linear from tail to head."""
        return self.tail + (self.head - self.tail) * (i - 1) / max(n - 2, 1)


def gait_from_parameters(n: int, values: dict) -> Gait:
    """The gait a params file's controller section describes (SI: rad, rad/s): ``gait`` names the
    family; ``envelope: [tail, head]`` goes with ``gait: envelope`` (snake-optimize writes it)."""
    family = values.get("gait", "lateral_undulation")
    shape: GaitShape = family
    if family == "envelope":
        envelope = values.get("envelope")
        if not isinstance(envelope, list | tuple) or len(envelope) != 2:
            raise GaitError(f"gait envelope needs envelope: [tail, head], got {envelope!r}")
        shape = LinearEnvelope(*envelope)
    elif family not in GAIT_SHAPES:
        raise GaitError(f"unknown gait {family!r}; choose one of {', '.join(GAIT_FAMILIES)}")
    return Gait(n=n, alpha=values.get("alpha", 0.0), omega=values.get("omega", 1.0), delta=values.get("delta", 0.0),
                gamma=values.get("gamma", 0.0), shape=shape)


def scaling(shape: GaitShape, n: int) -> Array:
    """g(i, n) for joints i = 1..n-1."""
    if isinstance(shape, str):
        if shape not in _SHAPES:
            choices = ", ".join(GAIT_SHAPES)
            raise GaitError(f"unknown gait {shape!r}; choose one of {choices} or pass a function g(i, n)")
        g = _SHAPES[shape]
    elif callable(shape):
        g = shape
    else:
        raise GaitError(f"gait shape must be a name or a function g(i, n), got {shape!r}")
    values = np.array([float(g(i, n)) for i in range(1, n)])
    if not np.all(np.isfinite(values)):
        raise GaitError("gait scaling g(i, n) returned a non-finite value")
    return values


@dataclass(frozen=True)
class Gait:
    """Eq. (19) in SI units: alpha, delta, gamma in rad, omega in rad/s."""

    n: int
    alpha: float
    omega: float
    delta: float
    gamma: float = 0.0
    shape: GaitShape = "lateral_undulation"

    def __post_init__(self) -> None:
        if isinstance(self.n, bool) or int(self.n) != self.n or self.n < 2:
            raise GaitError(f"n must be an integer >= 2, got {self.n!r}")
        for key in ("alpha", "omega", "delta", "gamma"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer) or not math.isfinite(v):
                raise GaitError(f"{key} must be a finite number, got {v!r}")
            object.__setattr__(self, key, float(v))
        if self.omega <= 0.0:
            raise GaitError(f"omega must be > 0 rad/s (a gait needs a frequency), got {self.omega}")
        object.__setattr__(self, "_g", scaling(self.shape, int(self.n)))
        object.__setattr__(self, "_offsets", np.arange(int(self.n) - 1) * self.delta)
        # eq. (19) and its two derivatives' amplitudes, once: the reference is taken every control period
        amplitudes = self.alpha * self._g  # type: ignore[attr-defined]
        object.__setattr__(self, "_amplitudes", amplitudes)
        object.__setattr__(self, "_rate_amplitudes", amplitudes * self.omega)
        object.__setattr__(self, "_acceleration_amplitudes", -amplitudes * self.omega**2)

    @classmethod
    def from_degrees(
        cls, n: int, alpha_deg: float, omega_deg_s: float, delta_deg: float, gamma_deg: float = 0.0,
        shape: GaitShape = "lateral_undulation",
    ) -> Gait:
        """The paper's units: degrees and degrees per second."""
        r = math.radians
        return cls(n=n, alpha=r(alpha_deg), omega=r(omega_deg_s), delta=r(delta_deg), gamma=r(gamma_deg), shape=shape)

    @property
    def period(self) -> float:
        """T = 2 pi / omega, one gait cycle."""
        return 2.0 * math.pi / self.omega

    @property
    def peak_joint_angle(self) -> float:
        """max over joints and time of |phi*_i(t)| = |alpha g(i, n)| + |gamma| (rad)."""
        return float(np.max(np.abs(self.amplitudes)) + abs(self.gamma)) if self.n > 1 else abs(self.gamma)

    @property
    def amplitudes(self) -> Array:
        """alpha g(i, n), i = 1..n-1."""
        return self.alpha * self._g  # type: ignore[attr-defined]

    def reference(self, t: float) -> tuple[Array, Array, Array]:
        """(phi*, phid*, phidd*) at time t, analytic."""
        return self.reference_from_phase(self.omega * t)

    def reference_from_phase(self, phase: float) -> tuple[Array, Array, Array]:
        """(phi*, phid*, phidd*) with omega t replaced by ``phase`` (lets a controller retune omega
        without a jump in phi*)."""
        ph = phase + self._offsets  # type: ignore[attr-defined]
        s = np.sin(ph)
        phi = self._amplitudes * s  # type: ignore[attr-defined]
        phi += self.gamma
        return (phi, self._rate_amplitudes * np.cos(ph),  # type: ignore[attr-defined]
                self._acceleration_amplitudes * s)  # type: ignore[attr-defined]
