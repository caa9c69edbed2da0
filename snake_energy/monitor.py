"""Streaming energy bookkeeping from stamped samples (no ROS): what the energy monitor computes.

Power sum u_i phid_i (eq. 22) and the forward velocity (eq. 3) are integrated with the trapezoidal
rule over message stamps; P_avg and v_bar are over the last complete gait cycle
[(k-1) T, k T] counted from the first joint sample (eq. 23); COT = E / (n m g d) (eq. 24) with
d = |p - p(0)|. Only stamps are used, never wall time, so a live run and its replayed bag give the
same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from numpy.typing import ArrayLike

from .metrics import GRAVITY, cost_of_transportation, joint_power


@dataclass
class CycleAverage:
    cycle: int  # 1-based index of the completed cycle
    t_start: float
    t_end: float
    value: float


@dataclass
class CycleIntegral:
    """Trapezoidal running integral of a sampled signal, with its average over each whole cycle.

    Cycle k spans [origin + (k-1) T, origin + k T]; the integral at a boundary is interpolated
    linearly between the samples around it. Samples must come in stamp order; an older or repeated
    stamp is ignored (returns False from :meth:`add`)."""

    period: float
    origin: float | None = None
    t_last: float | None = None
    y_last: float = 0.0
    total: float = 0.0
    completed: list[CycleAverage] = field(default_factory=list)
    _at_boundary: float = 0.0

    def add(self, t: float, y: float) -> bool:
        if self.t_last is None:
            self.t_last, self.y_last = t, y
            if self.origin is None:
                self.origin = t
            return True
        if t <= self.t_last:
            return False
        before, t_prev = self.total, self.t_last
        self.total += 0.5 * (self.y_last + y) * (t - t_prev)
        self.t_last, self.y_last = t, y
        while True:
            boundary = self.origin + (len(self.completed) + 1) * self.period
            if t + 1e-12 < boundary or boundary < t_prev:
                break
            at = before + (boundary - t_prev) / (t - t_prev) * (self.total - before)
            self.completed.append(CycleAverage(len(self.completed) + 1, boundary - self.period, boundary,
                                               (at - self._at_boundary) / self.period))
            self._at_boundary = at
        return True

    @property
    def last_cycle(self) -> CycleAverage | None:
        return self.completed[-1] if self.completed else None


class EnergyBook:
    """Energy, power, distance, COT and per-cycle P_avg / v_bar of one run."""

    def __init__(self, total_mass: float, period: float, g: float = GRAVITY) -> None:
        if not (total_mass > 0 and period > 0 and math.isfinite(period)):
            raise ValueError(f"total mass and gait period must be > 0, got {total_mass}, {period}")
        self.total_mass, self.period, self.g = total_mass, period, g
        self.energy_integral = CycleIntegral(period)
        self.forward_integral = CycleIntegral(period)
        self.p0: tuple[float, float] | None = None
        self.distance = 0.0

    def add_joint_sample(self, t: float, u: ArrayLike, phid: ArrayLike) -> bool:
        ok = self.energy_integral.add(t, float(joint_power(u, phid)))
        if self.forward_integral.origin is None:
            self.forward_integral.origin = self.energy_integral.origin  # cycles share one clock origin
        return ok

    def add_pose_sample(self, t: float, px: float, py: float, forward_velocity: float) -> bool:
        if self.p0 is None:
            self.p0 = (px, py)
        ok = self.forward_integral.add(t, forward_velocity)
        if ok:
            self.distance = math.hypot(px - self.p0[0], py - self.p0[1])
        return ok

    @property
    def power(self) -> float:
        return self.energy_integral.y_last

    @property
    def energy(self) -> float:
        return self.energy_integral.total

    @property
    def cot(self) -> float:
        return cost_of_transportation(self.energy, self.total_mass, self.distance, self.g)

    @property
    def p_avg(self) -> float:
        c = self.energy_integral.last_cycle
        return c.value if c else math.nan

    @property
    def v_bar(self) -> float:
        c = self.forward_integral.last_cycle
        return c.value if c else math.nan
