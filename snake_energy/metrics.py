"""Energy metrics, paper eqs. (22)-(24): joint power, average power per gait cycle, cost of transportation.

Conventions (docs/model.md): energy is the signed net joint work; averages are over whole gait
cycles T = 2 pi / omega; distance is the straight-line displacement of the CM from its start.
Every figure says in its name whether it covers the whole run (start-up included) or the steady
state (the last k cycles).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
GRAVITY = 9.81  # m/s^2, eq. (24)


class MetricError(ValueError):
    """Metrics asked of data that cannot give them."""


def joint_power(u: ArrayLike, phid: ArrayLike) -> Array | float:
    """sum_i u_i phid_i, the integrand of eq. (22); sums over the last axis."""
    return np.sum(np.asarray(u, float) * np.asarray(phid, float), axis=-1)


def cumulative_trapezoid(t: ArrayLike, y: ArrayLike) -> Array:
    """Running integral of sampled y(t), starting at 0 (trapezoidal rule)."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.ndim != 1 or y.shape != t.shape:
        raise MetricError(f"t and y must be 1-D of equal length, got {t.shape} and {y.shape}")
    if t.size and np.any(np.diff(t) < 0):
        raise MetricError("sample times must be non-decreasing")
    out = np.zeros_like(t)
    if t.size > 1:
        out[1:] = np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))
    return out


def energy_from_samples(t: ArrayLike, u: ArrayLike, phid: ArrayLike) -> float:
    """E_s of eq. (22) from sampled torques and joint rates (trapezoidal)."""
    c = cumulative_trapezoid(t, joint_power(u, phid))
    return float(c[-1]) if c.size else 0.0


def cost_of_transportation(energy: float, total_mass: float, distance: float, g: float = GRAVITY) -> float:
    """COT = E / (m_total g d), eq. (24)."""
    if total_mass <= 0 or g <= 0:
        raise MetricError(f"mass and g must be > 0, got {total_mass}, {g}")
    if not distance > 0:
        return math.nan
    return energy / (total_mass * g * distance)


def steady_state_window(t_end: float, period: float, cycles: int) -> tuple[float, float] | None:
    """The last ``cycles`` whole gait cycles ending at t_end; fewer when the run is shorter; None if not one."""
    if period <= 0 or cycles < 1:
        raise MetricError(f"period must be > 0 and cycles >= 1, got {period}, {cycles}")
    k = min(cycles, int(math.floor(t_end / period + 1e-9)))
    if k < 1:
        return None
    return t_end - k * period, t_end


def whole_run_window(t_end: float, period: float) -> tuple[float, float] | None:
    """All whole gait cycles from t = 0 that end by t_end (the start-up transient included)."""
    if period <= 0:
        raise MetricError(f"period must be > 0, got {period}")
    k = int(math.floor(t_end / period + 1e-9))
    if k < 1:
        return None
    return 0.0, k * period


def window_average(cumulative: Callable[[float], float], window: tuple[float, float] | None) -> float:
    """(F(t1) - F(t0)) / (t1 - t0) for a running integral F; P_avg of eq. (23) when F is the energy."""
    if window is None:
        return math.nan
    t0, t1 = window
    return (cumulative(t1) - cumulative(t0)) / (t1 - t0)


def sampled_cumulative(t: ArrayLike, running: ArrayLike) -> Callable[[float], float]:
    """Linear interpolation of a sampled running integral, for :func:`window_average`."""
    t = np.asarray(t, float)
    running = np.asarray(running, float)
    return lambda s: float(np.interp(s, t, running))


@dataclass(frozen=True)
class SwimMetrics:
    """The paper's figures for one swim. *_steady: last ``steady_cycles`` cycles before the end;
    *_whole_run: every whole cycle from t = 0; energy and cot: from t = 0 to the distance (or the
    end of the run when it was not reached)."""

    v_bar: float  # steady state forward velocity, m/s
    p_avg: float  # steady state average joint power, W
    v_bar_whole_run: float
    p_avg_whole_run: float
    energy: float  # J, 0 .. time_to_distance (or end)
    cot: float
    time_to_distance: float  # s; nan when not reached
    reached: bool
    distance: float  # m, |p(t_end) - p(0)|
    end_time: float
    heading_change: float  # rad
    steady_cycles: float  # cycles actually averaged over

    def to_dict(self) -> dict[str, float | bool]:
        """The metrics as plain floats and bools."""
        return {k: (bool(v) if isinstance(v, bool | np.bool_) else float(v)) for k, v in self.__dict__.items()}


def swim_metrics(
    *, energy_at: Callable[[float], float], forward_distance_at: Callable[[float], float], end_time: float,
    reached: bool, distance: float, period: float, total_mass: float, heading_change: float, steady_cycles: int = 2,
) -> SwimMetrics:
    """Metrics from running integrals of joint power (energy_at) and of forward velocity (forward_distance_at)."""
    steady = steady_state_window(end_time, period, steady_cycles)
    whole = whole_run_window(end_time, period)
    energy = energy_at(end_time)
    return SwimMetrics(
        v_bar=window_average(forward_distance_at, steady),
        p_avg=window_average(energy_at, steady),
        v_bar_whole_run=window_average(forward_distance_at, whole),
        p_avg_whole_run=window_average(energy_at, whole),
        energy=energy,
        cot=cost_of_transportation(energy, total_mass, distance),
        time_to_distance=end_time if reached else math.nan,
        reached=reached,
        distance=distance,
        end_time=end_time,
        heading_change=heading_change,
        steady_cycles=(steady[1] - steady[0]) / period if steady else 0.0,
    )
