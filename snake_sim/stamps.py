"""Stamps as integer nanoseconds, the way ROS carries them (sec, nanosec), and their one conversion to seconds."""

from __future__ import annotations


def stamp_seconds(nanoseconds: int) -> float:
    """sec + nanosec * 1e-9 of an integer-nanosecond stamp: every component that turns a stamp into a
    time (simulator, controller, monitor, bag analysis, the ROS-free runs) gets the same float."""
    return nanoseconds // 1_000_000_000 + (nanoseconds % 1_000_000_000) * 1e-9
