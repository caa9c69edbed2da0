"""The player's bag-time clock under pause, resume, rate changes and play-next (ROS-free)."""

import math

import pytest

from snake_sim.bag.playback import PlaybackClock


def test_bag_time_follows_the_rate_stands_still_paused_and_never_jumps():
    wall = [100.0]
    clock = PlaybackClock(rate=2.0, now=lambda: wall[0])
    wall[0] += 1.0
    assert clock.position() == 2_000_000_000
    clock.pause()
    wall[0] += 5.0
    assert clock.position() == 2_000_000_000 and clock.seconds_until(2_500_000_000) == math.inf
    clock.resume()
    assert clock.seconds_until(2_500_000_000) == pytest.approx(0.25)
    assert clock.set_rate(0.5) and not clock.set_rate(0.0) and not clock.set_rate(math.nan) and clock.rate == 0.5
    wall[0] += 1.0
    assert clock.position() == 2_500_000_000
    clock.toggle()
    assert clock.paused
    clock.step_to(3_000_000_000)  # play-next published the message at 3 s
    assert clock.position() == 3_000_000_000 and clock.paused
    with pytest.raises(ValueError):
        PlaybackClock(rate=-1.0)
