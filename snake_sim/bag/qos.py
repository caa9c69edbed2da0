"""QoS profiles as plain data, the way rosbag2 (metadata version 9) stores them: lower-case policy names
and {sec, nsec} durations. No ROS needed; :mod:`.ros_qos` converts to and from rclpy in the nodes."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import yaml

# Metadata versions <= 8 stored the policies as rmw enum values.
_POLICY_VALUES = {
    "history": {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"},
    "reliability": {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"},
    "durability": {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"},
    "liveliness": {0: "system_default", 1: "automatic", 2: "manual_by_node", 3: "manual_by_topic", 4: "unknown",
                   5: "best_available"},
}
INFINITE_NS = 9223372036854775807  # rmw's "infinite" duration as rosbag2 writes it


@dataclass(frozen=True)
class QosDuration:
    """A QoS duration as rosbag2 stores it."""
    sec: int = 0
    nsec: int = 0

    @property
    def nanoseconds(self) -> int:
        """The duration in nanoseconds."""
        return self.sec * 1_000_000_000 + self.nsec

    @classmethod
    def from_nanoseconds(cls, ns: int) -> QosDuration:
        """A duration of ``ns`` nanoseconds."""
        return cls(sec=int(ns) // 1_000_000_000, nsec=int(ns) % 1_000_000_000)

    @classmethod
    def from_value(cls, value: Any) -> QosDuration:
        """A duration from metadata's mapping ({sec, nsec}); zero for anything else."""
        if not isinstance(value, dict):
            return cls()
        return cls(sec=int(value.get("sec", 0) or 0), nsec=int(value.get("nsec", 0) or 0))


@dataclass(frozen=True)
class QosProfile:
    """One offered QoS profile of a recorded topic (rosbag2's ``offered_qos_profiles`` entry)."""

    history: str = "keep_last"
    depth: int = 0
    reliability: str = "reliable"
    durability: str = "volatile"
    deadline: QosDuration = field(default_factory=QosDuration)
    lifespan: QosDuration = field(default_factory=QosDuration)
    liveliness: str = "automatic"
    liveliness_lease_duration: QosDuration = field(default_factory=QosDuration)
    avoid_ros_namespace_conventions: bool = False

    def to_dict(self) -> dict[str, Any]:
        """The profile as rosbag2's YAML mapping."""
        def duration(d: QosDuration) -> dict[str, int]:
            return {"sec": d.sec, "nsec": d.nsec}

        return {
            "history": self.history, "depth": self.depth, "reliability": self.reliability,
            "durability": self.durability, "deadline": duration(self.deadline), "lifespan": duration(self.lifespan),
            "liveliness": self.liveliness, "liveliness_lease_duration": duration(self.liveliness_lease_duration),
            "avoid_ros_namespace_conventions": self.avoid_ros_namespace_conventions,
        }

    @classmethod
    def from_dict(cls, d: Any) -> QosProfile:
        """From any metadata version's mapping; missing or unreadable fields take rosbag2's defaults."""
        if not isinstance(d, dict):
            return cls()

        def policy(key: str, default: str) -> str:
            value = d.get(key, default)
            if isinstance(value, int) and not isinstance(value, bool):
                return _POLICY_VALUES[key].get(value, "unknown")
            return str(value).lower()

        try:
            depth = int(d.get("depth") or 0)
        except (TypeError, ValueError):
            depth = 0
        return cls(history=policy("history", "keep_last"), depth=depth,
                   reliability=policy("reliability", "reliable"), durability=policy("durability", "volatile"),
                   deadline=QosDuration.from_value(d.get("deadline")),
                   lifespan=QosDuration.from_value(d.get("lifespan")),
                   liveliness=policy("liveliness", "automatic"),
                   liveliness_lease_duration=QosDuration.from_value(d.get("liveliness_lease_duration")),
                   avoid_ros_namespace_conventions=bool(d.get("avoid_ros_namespace_conventions", False)))


def dump_qos_list(profiles: list[QosProfile]) -> str:
    """The YAML text rosbag2 stores in the MCAP channel metadata ``offered_qos_profiles``."""
    return yaml.safe_dump([p.to_dict() for p in profiles], default_flow_style=False, sort_keys=False)


def load_qos_list(text: Any) -> list[QosProfile]:
    """Profiles from channel metadata text (YAML) or from an already parsed list; [] when unreadable."""
    if isinstance(text, str):
        if not text:
            return []
        try:
            text = yaml.safe_load(text)
        except yaml.YAMLError:
            return []
    return [QosProfile.from_dict(d) for d in text] if isinstance(text, list) else []
