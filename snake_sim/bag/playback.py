"""Where playback stands in bag time under pause, resume, rate changes and play-next: the player's
controls (rosbag2's ``~/pause``, ``~/resume``, ``~/toggle_paused``, ``~/set_rate``, ``~/play_next``),
without ROS.

Bag time is counted in nanoseconds from the playback's start (the start offset). Playing, it advances
at ``rate`` times the wall clock from the last anchor; paused, it stands still. Each control re-anchors,
so no change ever makes bag time jump.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class PlaybackClock:
    """Bag time under the player's controls: pause, resume, rate and play-next."""
    def __init__(self, rate: float = 1.0, paused: bool = False, now: Callable[[], float] = time.monotonic) -> None:
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"rate must be > 0, got {rate}")
        self._now = now
        self.rate = float(rate)
        self.paused = bool(paused)
        self._anchor_bag = 0  # ns of bag time at the anchor
        self._anchor_wall = now()

    def position(self) -> int:
        """Bag time reached now (ns from the playback's start)."""
        if self.paused:
            return self._anchor_bag
        return self._anchor_bag + round((self._now() - self._anchor_wall) * self.rate * 1e9)

    def seconds_until(self, bag_ns: int) -> float:
        """Wall seconds until ``bag_ns`` is due (<= 0: due; inf while paused)."""
        if self.paused:
            return math.inf
        return (bag_ns - self._anchor_bag) * 1e-9 / self.rate - (self._now() - self._anchor_wall)

    def _anchor(self) -> None:
        self._anchor_bag, self._anchor_wall = self.position(), self._now()

    def pause(self) -> None:
        """Bag time stands still."""
        self._anchor()
        self.paused = True

    def resume(self) -> None:
        """Bag time runs again from where it stood."""
        self._anchor()
        self.paused = False

    def toggle(self) -> None:
        """Pause when playing, resume when paused."""
        self.resume() if self.paused else self.pause()

    def set_rate(self, rate: float) -> bool:
        """False (and the rate unchanged) unless 0 < rate < inf, as rosbag2's ~/set_rate answers."""
        if not (math.isfinite(rate) and rate > 0):
            return False
        self._anchor()
        self.rate = float(rate)
        return True

    def step_to(self, bag_ns: int) -> None:
        """Paused, play-next: bag time moves to the message just published."""
        self._anchor_bag, self._anchor_wall = max(self._anchor_bag, bag_ns), self._now()
