"""Read a bag (directory with metadata.yaml, or a bare .mcap file) in log-time order, without rclpy."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader

from .errors import CorruptBagError, NotABagError
from .qos import QosDict, load_qos_list
from .recover import MCAP_MAGIC


@dataclass(frozen=True)
class Topic:
    name: str
    type: str
    offered_qos_profiles: list[QosDict]


@dataclass(frozen=True)
class BagMessage:
    topic: str
    log_time: int
    data: bytes


def bag_files(path: Path | str) -> list[Path]:
    """The MCAP files of a bag, in order."""
    path = Path(path)
    if path.is_file():
        with path.open("rb") as f:
            if f.read(8) != MCAP_MAGIC:
                raise NotABagError(f"{path} is not an MCAP file")
        return [path]
    if not path.is_dir():
        raise NotABagError(f"{path} does not exist")
    meta = path / "metadata.yaml"
    if not meta.is_file():
        raise NotABagError(f"{path} has no metadata.yaml: not a rosbag2 bag (try `recover {path}`)")
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
        files = [path / name for name in info["relative_file_paths"]]
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise NotABagError(f"{meta} is not rosbag2 metadata: {exc}") from None
    for f in files:
        if not f.is_file():
            raise CorruptBagError(f"{f} is listed in metadata.yaml but missing")
    return files


def read_bag(path: Path | str, topics: set[str] | None = None) -> tuple[dict[str, Topic], Iterator[BagMessage]]:
    """Topics of the bag and an iterator over its messages (log-time order within each file)."""
    files = bag_files(path)
    found: dict[str, Topic] = {}
    for f in files:
        try:
            with f.open("rb") as stream:
                summary = make_reader(stream).get_summary()
        except (McapError, ValueError, EOFError, OSError) as exc:
            raise CorruptBagError(f"{f} cannot be read ({exc}); if the recorder was killed, run `recover`") from None
        if summary is None:
            raise CorruptBagError(f"{f} has no summary (unfinished?); run `recover` on the bag")
        for channel in summary.channels.values():
            schema = summary.schemas.get(channel.schema_id)
            if schema is None or channel.topic in found:
                continue
            found[channel.topic] = Topic(channel.topic, schema.name,
                                         load_qos_list(channel.metadata.get("offered_qos_profiles", "")))

    def messages() -> Iterator[BagMessage]:
        for f in files:
            with f.open("rb") as stream:
                try:
                    for _schema, channel, message in make_reader(stream).iter_messages(
                            topics=sorted(topics) if topics else None, log_time_order=True):
                        yield BagMessage(channel.topic, message.log_time, message.data)
                except (McapError, ValueError, EOFError) as exc:
                    raise CorruptBagError(f"{f}: {exc}") from None

    return found, messages()
