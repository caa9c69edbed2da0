"""rosbag2's bag metadata (``metadata.yaml``, version 9) as typed data, without ROS.

The field names are rosbag2's; times are integer nanoseconds. :meth:`BagMetadata.from_dict` reads
every version rosbag2 has written (4-9: older ones lack some fields and stored the QoS profiles as
a YAML string); :meth:`BagMetadata.to_dict` writes version 9 exactly as rosbag2 does.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from snake_sim.bag.errors import NotABagError
from snake_sim.bag.qos import QosProfile, load_qos_list

MCAP_MAGIC = b"\x89MCAP0\r\n"
STORAGE = "mcap"
VERSION = 9
ROS_DISTRO = "jazzy"
OUTER_KEY = "rosbag2_bagfile_information"


@dataclass(frozen=True)
class TopicMetadata:
    """A topic as metadata.yaml lists it."""
    name: str
    type: str  # pkg/msg/Type
    serialization_format: str = "cdr"
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ""


@dataclass(frozen=True)
class TopicInformation:
    """A topic and how many messages the bag holds of it."""
    topic_metadata: TopicMetadata
    message_count: int = 0


@dataclass(frozen=True)
class FileInformation:
    """One storage file: its path, time span and message count."""
    path: str
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0


@dataclass(frozen=True)
class BagMetadata:
    """metadata.yaml's bag information (rosbag2 metadata version 9)."""
    version: int = VERSION
    storage_identifier: str = STORAGE
    duration_ns: int = 0
    starting_time_ns: int = 0
    message_count: int = 0
    topics_with_message_count: list[TopicInformation] = field(default_factory=list)
    compression_format: str = ""
    compression_mode: str = ""
    relative_file_paths: list[str] = field(default_factory=list)
    files: list[FileInformation] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ROS_DISTRO

    @property
    def topics(self) -> dict[str, TopicInformation]:
        """The topics by name."""
        return {t.topic_metadata.name: t for t in self.topics_with_message_count}

    def to_dict(self) -> dict[str, Any]:
        """The metadata as rosbag2's YAML mapping."""
        return {
            "version": self.version,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": self.duration_ns},
            "starting_time": {"nanoseconds_since_epoch": self.starting_time_ns},
            "message_count": self.message_count,
            "topics_with_message_count": [
                {"topic_metadata": _topic_dict(t.topic_metadata), "message_count": t.message_count}
                for t in self.topics_with_message_count],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": list(self.relative_file_paths),
            "files": [{"path": f.path, "starting_time": {"nanoseconds_since_epoch": f.starting_time_ns},
                       "duration": {"nanoseconds": f.duration_ns}, "message_count": f.message_count}
                      for f in self.files],
            "custom_data": dict(self.custom_data),
            "ros_distro": self.ros_distro,
        }

    def yaml_text(self, outer_key: bool = True) -> str:
        """metadata.yaml's text (``outer_key``) or the MCAP ``rosbag2`` record's serialized_metadata."""
        data = self.to_dict()
        if not data["custom_data"]:
            data["custom_data"] = None  # rosbag2 (yaml-cpp) writes an empty map as ``~``
        return yaml.dump({OUTER_KEY: data} if outer_key else data, Dumper=_Rosbag2Dumper,
                         default_flow_style=False, sort_keys=False)

    @classmethod
    def from_dict(cls, d: Any) -> BagMetadata:
        """Metadata of any version (the mapping inside ``rosbag2_bagfile_information``); ValueError if it is
        not bag metadata at all."""
        if not isinstance(d, dict) or "version" not in d:
            raise ValueError("no rosbag2 bag information (version missing)")

        def ns(value: Any, key: str) -> int:
            return int(value.get(key, 0) or 0) if isinstance(value, dict) else 0

        topics = []
        for entry in d.get("topics_with_message_count") or []:
            meta = entry.get("topic_metadata") or {}
            topics.append(TopicInformation(
                TopicMetadata(name=str(meta["name"]), type=str(meta["type"]),
                              serialization_format=str(meta.get("serialization_format") or "cdr"),
                              offered_qos_profiles=load_qos_list(meta.get("offered_qos_profiles") or []),
                              type_description_hash=str(meta.get("type_description_hash") or "")),
                int(entry.get("message_count") or 0)))
        files = [FileInformation(path=str(f["path"]),
                                 starting_time_ns=ns(f.get("starting_time"), "nanoseconds_since_epoch"),
                                 duration_ns=ns(f.get("duration"), "nanoseconds"),
                                 message_count=int(f.get("message_count") or 0))
                 for f in d.get("files") or []]
        custom = d.get("custom_data") or {}
        return cls(version=int(d["version"]), storage_identifier=str(d.get("storage_identifier") or ""),
                   duration_ns=ns(d.get("duration"), "nanoseconds"),
                   starting_time_ns=ns(d.get("starting_time"), "nanoseconds_since_epoch"),
                   message_count=int(d.get("message_count") or 0), topics_with_message_count=topics,
                   compression_format=str(d.get("compression_format") or ""),
                   compression_mode=str(d.get("compression_mode") or ""),
                   relative_file_paths=[str(p) for p in d.get("relative_file_paths") or []], files=files,
                   custom_data={str(k): str(v) for k, v in custom.items()} if isinstance(custom, dict) else {},
                   ros_distro=str(d.get("ros_distro") or ""))


class _Rosbag2Dumper(yaml.SafeDumper):
    """Safe YAML with null written as ``~``, as yaml-cpp writes it."""


_Rosbag2Dumper.add_representer(type(None),
                               lambda dumper, _value: dumper.represent_scalar("tag:yaml.org,2002:null", "~"))


def _topic_dict(t: TopicMetadata) -> dict[str, Any]:
    return {"name": t.name, "type": t.type, "serialization_format": t.serialization_format,
            "offered_qos_profiles": [q.to_dict() for q in t.offered_qos_profiles],
            "type_description_hash": t.type_description_hash}


def read_metadata(bag_dir: Path | str) -> BagMetadata:
    """``bag_dir/metadata.yaml``; NotABagError if missing or not rosbag2 metadata."""
    path = Path(bag_dir) / "metadata.yaml"
    if not path.is_file():
        raise NotABagError(f"{bag_dir} has no metadata.yaml: not a rosbag2 bag (try `recover {bag_dir}`)")
    try:
        return BagMetadata.from_dict(yaml.safe_load(path.read_text())[OUTER_KEY])
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise NotABagError(f"{path} is not rosbag2 metadata: {exc}") from None


def write_metadata(bag_dir: Path | str, metadata: BagMetadata) -> Path:
    """Write ``bag_dir/metadata.yaml`` atomically (a crash leaves the old file or the new one)."""
    path = Path(bag_dir) / "metadata.yaml"
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(metadata.yaml_text())
    os.replace(tmp, path)
    return path
