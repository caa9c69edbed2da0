"""QoS profiles as rosbag2 (metadata version 9) writes them: lower-case policy names, {sec, nsec} durations."""

from __future__ import annotations

from typing import Any

import yaml
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy

QosDict = dict[str, Any]


def _duration(d: Duration) -> dict[str, int]:
    ns = int(d.nanoseconds)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_to_dict(q: QoSProfile) -> QosDict:
    return {
        "history": q.history.name.lower(),
        "depth": int(q.depth),
        "reliability": q.reliability.name.lower(),
        "durability": q.durability.name.lower(),
        "deadline": _duration(q.deadline),
        "lifespan": _duration(q.lifespan),
        "liveliness": q.liveliness.name.lower(),
        "liveliness_lease_duration": _duration(q.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


def _policy(enum, value: Any):
    if isinstance(value, int):  # metadata version <= 8 stored the enum values
        return enum(value)
    return enum[str(value).upper()]


def qos_from_dict(d: QosDict) -> QoSProfile:
    """A profile for republishing what was recorded (history keep_last with at least depth 1)."""
    history = _policy(HistoryPolicy, d.get("history", "keep_last"))
    if history not in (HistoryPolicy.KEEP_LAST, HistoryPolicy.KEEP_ALL):
        history = HistoryPolicy.KEEP_LAST
    depth = int(d.get("depth") or 0) or 100  # discovery reports depth 0 (unknown): keep a deep queue

    def dur(key: str) -> Duration:
        v = d.get(key) or {"sec": 0, "nsec": 0}
        return Duration(nanoseconds=int(v["sec"]) * 1_000_000_000 + int(v["nsec"]))

    profile = QoSProfile(history=history, depth=depth,
                         reliability=_policy(ReliabilityPolicy, d.get("reliability", "reliable")),
                         durability=_policy(DurabilityPolicy, d.get("durability", "volatile")),
                         liveliness=_policy(LivelinessPolicy, d.get("liveliness", "automatic")))
    infinite = 9223372036854775807
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        value = dur(key)
        if 0 < value.nanoseconds < infinite:
            setattr(profile, key, value)
    return profile


def dump_qos_list(profiles: list[QosDict]) -> str:
    """The YAML text rosbag2 stores in the MCAP channel metadata ``offered_qos_profiles``."""
    return yaml.safe_dump(profiles, default_flow_style=False, sort_keys=False)


def load_qos_list(text: str) -> list[QosDict]:
    if not text:
        return []
    data = yaml.safe_load(text)
    return data if isinstance(data, list) else []
