"""Percentiles of the last N real-time ticks' lateness, at any moment, without a stall.

The simulator reports p50 and p99 lateness over the last minute in its diagnostics once a second.
``np.percentile`` over a 60,000-tick deque takes the simulator's main thread several periods each
time, so the loop would run late once a second. :class:`LatenessWindow` keeps a histogram with bins 1 % wide (a
relative-error sketch, as DDSketch does, plus a ring of the window's bins so that old ticks leave
it), so adding a tick is O(1) and a percentile is a cumulative sum over about 2,000 bins.
"""

from __future__ import annotations

import math
from itertools import accumulate

FLOOR = 1e-6  # s: lateness below this falls into the first bin, reported as 0
RESOLUTION = 0.01  # relative width of a bin: percentiles are exact to +-0.5 %
CEILING = 1e4  # s: longer lateness falls into the last bin, reported as this


class LatenessWindow:
    """The lateness (s, >= 0) of the last ``size`` ticks and their percentiles to RESOLUTION / 2."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"window size must be >= 1, got {size}")
        self.size = size
        self._growth = math.log1p(RESOLUTION)
        self._bins = [0] * (self._bin(CEILING) + 1)
        self._ring = [0] * size
        self.count = 0  # ticks added in all (the window holds the last min(count, size))

    def _bin(self, lateness: float) -> int:
        if not lateness >= FLOOR:  # NaN too
            return 0
        return 1 + int(math.log(min(lateness, CEILING) / FLOOR) / self._growth)

    def _value(self, b: int) -> float:
        """A bin's representative lateness: the geometric middle of its range."""
        if b == 0:
            return 0.0
        return min(FLOOR * math.exp((b - 0.5) * self._growth), CEILING)

    def add(self, lateness: float) -> None:
        """One tick's lateness, s."""
        b = self._bin(lateness)
        slot = self.count % self.size
        if self.count >= self.size:
            self._bins[self._ring[slot]] -= 1
        self._ring[slot] = b
        self._bins[b] += 1
        self.count += 1

    def __len__(self) -> int:
        return min(self.count, self.size)

    def percentiles(self, qs: tuple[float, ...]) -> tuple[float, ...]:
        """The ``qs`` (0-100) percentiles of the window, nearest rank; 0.0 each when it is empty."""
        n = len(self)
        if n == 0:
            return tuple(0.0 for _ in qs)
        ranks = [max(1, math.ceil(q / 100.0 * n)) for q in qs]
        out = [0.0] * len(qs)
        pending = sorted(range(len(qs)), key=lambda i: ranks[i])
        for b, cumulative in enumerate(accumulate(self._bins)):
            while pending and cumulative >= ranks[pending[0]]:
                out[pending.pop(0)] = self._value(b)
            if not pending:
                break
        return tuple(out)
