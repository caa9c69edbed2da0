"""Stamps as integer nanoseconds, the way ROS carries them (sec, nanosec), and their one conversion to
seconds. ROS-free: a stamp is anything with ``sec`` and ``nanosec`` (builtin_interfaces/Time, a rosbags
message, cdr's decoded stamps) or an int of nanoseconds."""

from __future__ import annotations

from typing import Protocol


class Stamp(Protocol):
    """A ROS time stamp (builtin_interfaces/Time or rosbags' equivalent)."""
    sec: int
    nanosec: int


def stamp_ns(stamp: Stamp | int) -> int:
    """Integer nanoseconds of a stamp."""
    if isinstance(stamp, int):
        return stamp
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_seconds(stamp: Stamp | int) -> float:
    """sec + nanosec * 1e-9: every component that turns a stamp into a time (simulator, controller,
    monitor, bag analysis, the ROS-free runs) gets the same float."""
    nanoseconds = stamp_ns(stamp)
    return nanoseconds // 1_000_000_000 + (nanoseconds % 1_000_000_000) * 1e-9
