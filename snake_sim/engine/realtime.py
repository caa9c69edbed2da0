"""The real-time clock of a session: when each period is due, how late each tick is, and what is given
up when the machine stalls. ROS-free; the clock is injected, so tests run it on a fake one."""

from __future__ import annotations

from collections.abc import Callable

from snake_sim.engine.diagnostics import Counters
from snake_sim.engine.lateness import LatenessWindow

MAX_CATCH_UP = 10  # periods one real-time tick may advance (the next tick, due at once, goes on)
# s a real-time run may fall behind its schedule and still catch up every period: a shared virtual
# machine stalls whole for tens of milliseconds a few times a minute, longer than MAX_CATCH_UP periods.
MAX_BEHIND = 0.25
LATENESS_WINDOW = 60_000  # ticks whose lateness the percentiles cover (a minute at 1 kHz)


class RealtimeClock:
    """Period k + 1 is due at ``wall_start + (k + 1) dt``; simulated time slips (``wall_start`` moves)
    only when periods are dropped or the session resumes after a pause."""

    def __init__(self, dt: float, clock: Callable[[], float]) -> None:
        self.dt, self.clock = dt, clock
        self.wall_start = clock()
        self.lateness = LatenessWindow(LATENESS_WINDOW)  # per tick, for percentiles

    def periods_due(self, k: int, counters: Counters) -> int:
        """How many periods to advance now, at state k (at most MAX_CATCH_UP); counts this tick's
        lateness, and drops what lies more than MAX_BEHIND behind."""
        elapsed = self.clock() - self.wall_start
        behind = int(elapsed / self.dt) - k
        if behind <= 0:
            return 0
        lateness = max(elapsed - (k + 1) * self.dt, 0.0)
        counters.max_lateness = max(counters.max_lateness, elapsed - (k + 1) * self.dt)
        counters.lateness_sum += lateness
        counters.lateness_count += 1
        self.lateness.add(lateness)
        if behind > 1:
            counters.late_ticks += 1
        owed = max(1, int(MAX_BEHIND / self.dt))
        if behind > owed:
            counters.dropped_periods += behind - owed
            self.wall_start += (behind - owed) * self.dt  # simulated time slips
            behind = owed
        return min(behind, MAX_CATCH_UP)

    def seconds_until_due(self, k: int) -> float:
        """Wall seconds until period k + 1 is due (<= 0: due now)."""
        return self.wall_start + (k + 1) * self.dt - self.clock()

    def resume(self, k: int) -> None:
        """Simulated time goes on from state k where it stopped (after a pause)."""
        self.wall_start = self.clock() - k * self.dt
