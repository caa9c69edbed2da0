"""The robot advanced one control period at a time: its state and stamp, the torque in force, the
joint work, and the recent states that late real-time commands are anchored at. ROS-free."""

from __future__ import annotations

import math
import time
from collections import OrderedDict

import numpy as np
from numpy.typing import NDArray

from snake_sim.physics.fixed_step import FixedStepIntegrator, StepResult
from snake_sim.physics.model import SnakeModel
from snake_sim.physics.servo import CommandAnchor, JointCommand
from snake_sim.stamps import stamp_seconds

Array = NDArray[np.float64]


class Plant:
    """The physics of a session: ``advance`` integrates one period (raises SimulationDiverged)."""

    def __init__(self, model: SnakeModel, integrator: FixedStepIntegrator, x0: Array, dt_ns: int,
                 history_periods: int, keeps_history: bool) -> None:
        if isinstance(dt_ns, bool) or not isinstance(dt_ns, int) or dt_ns <= 0:
            raise ValueError(f"control period must be a positive whole number of nanoseconds, got {dt_ns!r}")
        x0 = np.array(x0, dtype=float)
        if x0.shape != (model.layout.size,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"initial state must be {model.layout.size} finite values")
        self.model, self.integrator, self.x0 = model, integrator, x0
        self.dt_ns, self.dt = dt_ns, dt_ns * 1e-9
        self.history_periods, self.keeps_history = history_periods, keeps_history
        position = model.layout.position
        self._position = (position.start, position.start + 1)
        self.k = 0
        self.applied_work = 0.0  # J: joint work of every period stepped (resets do not undo it)
        self.physics_seconds = 0.0
        self._joints_of: Array | None = None
        self.restart()

    def restart(self) -> None:
        """Back to the initial state (the step counter, and so the stamps, go on)."""
        self.x = self.x0.copy()
        self.effort = np.zeros(self.model.n - 1)  # torque in force just before the current stamp
        self.last_step: StepResult | None = None
        self.history: OrderedDict[int, tuple[Array, Array]] = OrderedDict()
        self.remember()

    @property
    def stamp_ns(self) -> int:
        """The current state's stamp, ns."""
        return self.k * self.dt_ns

    @property
    def t(self) -> float:
        """The current state's time, s."""
        return stamp_seconds(self.stamp_ns)

    def joints(self) -> tuple[Array, Array]:
        """(phi, phid) of the current state (computed once per state: each period's publication, its
        command and its bookkeeping all ask)."""
        if self._joints_of is not self.x:  # x is replaced, never changed in place
            self._joints, self._joints_of = self.model.joints(self.x), self.x
        return self._joints

    def power(self) -> float:
        """Joint power at the current stamp, W (the torque in force just before it, eq. 22)."""
        return float(self.effort @ self.joints()[1])

    def distance(self) -> float:
        """How far the CM has moved from the initial state, m."""
        px, py = self._position
        return math.hypot(float(self.x[px] - self.x0[px]), float(self.x[py] - self.x0[py]))

    def remember(self) -> None:
        """Keep the current joints for the commands that will answer this state late."""
        if self.keeps_history:
            self.history[self.stamp_ns] = self.joints()
            while len(self.history) > self.history_periods:
                self.history.popitem(last=False)

    def advance(self, command: JointCommand, answers: int | None) -> StepResult:
        """One period under ``command``, computed from the state stamped ``answers`` (None: this one)."""
        if answers is not None and answers != self.stamp_ns:
            phi, phid = self.history[answers]
            anchor = CommandAnchor(age=(self.stamp_ns - answers) * 1e-9, phi=phi, phid=phid)
        else:  # the command answers this very state
            anchor = CommandAnchor(0.0, *self.joints())
        start = time.perf_counter()
        result = self.integrator.step(self.x, self.dt, command, anchor, self.effort)
        self.physics_seconds += time.perf_counter() - start
        self.x, self.effort, self.last_step = result.x, result.effort, result
        self.applied_work += result.work
        self.k += 1
        self.remember()
        return result
