"""Read a rosbag2 MCAP bag (a directory with metadata.yaml, or a bare .mcap file); needs no ROS.

    with BagReader("bags/swim") as bag:
        for m in bag.messages(topics=["/joint_states"], start=t0, stop=t1):
            ...  # m.topic, m.log_time (ns), m.data (CDR bytes)

Messages come in log-time order within each file, files in the order metadata.yaml lists them.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader

from .errors import BagError, CorruptBagError, NotABagError
from .metadata import MCAP_MAGIC, BagMetadata, read_metadata
from .qos import QosProfile, load_qos_list


@dataclass(frozen=True)
class Topic:
    """A recorded topic as the MCAP files describe it."""

    name: str
    type: str  # pkg/msg/Type
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0


@dataclass(frozen=True)
class BagMessage:
    topic: str
    log_time: int  # ns
    data: bytes  # serialized (CDR)


class BagReader:
    """A bag opened for reading; a context manager. Raises the :mod:`.errors` types, never mcap's."""

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.metadata: BagMetadata | None = None  # None for a bare .mcap file
        self.files: list[Path] = []
        self.topics: dict[str, Topic] = {}
        self._open = False

    def open(self) -> BagReader:
        if self.path.is_file():
            with self.path.open("rb") as f:
                if f.read(8) != MCAP_MAGIC:
                    raise NotABagError(f"{self.path} is not an MCAP file")
            self.files = [self.path]
        elif self.path.is_dir():
            self.metadata = read_metadata(self.path)
            self.files = [self.path / name for name in self.metadata.relative_file_paths]
            missing = [f for f in self.files if not f.is_file()]
            if missing:
                raise CorruptBagError(f"{missing[0]} is listed in metadata.yaml but missing")
        else:
            raise NotABagError(f"{self.path} does not exist")
        self.topics = {}
        counts: dict[str, int] = {}
        for f in self.files:
            summary = self._summary(f)
            for channel_id, channel in summary.channels.items():
                schema = summary.schemas.get(channel.schema_id)
                if schema is None:
                    continue
                if summary.statistics is not None:
                    counts[channel.topic] = (counts.get(channel.topic, 0)
                                             + summary.statistics.channel_message_counts.get(channel_id, 0))
                if channel.topic not in self.topics:
                    self.topics[channel.topic] = Topic(
                        channel.topic, schema.name, load_qos_list(channel.metadata.get("offered_qos_profiles", "")),
                        channel.metadata.get("topic_type_hash", ""))
        self.topics = {name: Topic(t.name, t.type, t.offered_qos_profiles, t.type_description_hash,
                                   counts.get(name, 0)) for name, t in self.topics.items()}
        self._open = True
        return self

    @staticmethod
    def _summary(f: Path):
        try:
            with f.open("rb") as stream:
                summary = make_reader(stream).get_summary()
        except (McapError, ValueError, EOFError, OSError, KeyError) as exc:
            raise CorruptBagError(f"{f} cannot be read ({exc}); if the recorder was killed, run `recover`") from None
        if summary is None:
            raise CorruptBagError(f"{f} has no summary (unfinished?); run `recover` on the bag")
        return summary

    def close(self) -> None:
        self._open = False

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    def messages(self, topics: Iterable[str] | None = None, start: int | None = None,
                 stop: int | None = None) -> Iterator[BagMessage]:
        """Messages of ``topics`` (all if None) with start <= log_time < stop (ns; None: unbounded).

        Every chunk's CRC is checked: a damaged chunk raises CorruptBagError naming the file, after
        the messages of the chunks before it (never garbage)."""
        if not self._open:
            raise BagError("the bag is not open (use `with BagReader(path) as bag:` or open())")
        wanted = sorted(set(topics)) if topics is not None else None
        for f in self.files:
            with f.open("rb") as stream:
                try:
                    for _schema, channel, message in make_reader(stream, validate_crcs=True).iter_messages(
                            topics=wanted, starting_at=start, ending_before=stop, log_time_order=True):
                        yield BagMessage(channel.topic, message.log_time, message.data)
                except Exception as exc:  # noqa: BLE001 - mcap, zstd, lz4 and struct all raise their own types
                    raise CorruptBagError(f"{f} is damaged ({type(exc).__name__}: {exc}); `recover` keeps "
                                          "what precedes the damage") from None
