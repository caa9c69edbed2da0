"""Reading a recorded bag in tests: every message with its log time, and header stamps as nanoseconds."""

from __future__ import annotations

from typing import Any

from rosbags.highlevel import AnyReader

from snake_sim.stamps import stamp_ns


def read_all(bag: Any) -> dict[str, list]:
    """topic -> [(log time, message)] of a bag, read with rosbags (strict CDR sizes)."""
    out: dict[str, list] = {}
    with AnyReader([bag]) as reader:
        for conn, log_time, raw in reader.messages():
            out.setdefault(conn.topic, []).append((log_time, reader.deserialize(raw, conn.msgtype)))
    return out


def ns(msg: Any) -> int:
    """A recorded message's header stamp in integer nanoseconds."""
    return stamp_ns(msg.header.stamp)
