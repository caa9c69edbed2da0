"""Read a rosbag2 MCAP bag (a directory with metadata.yaml, or a bare .mcap file); needs no ROS.

    with BagReader("bags/swim") as bag:
        for m in bag.messages(topics=["/joint_states"], start=t0, stop=t1):
            ...  # m.topic, m.log_time (ns), m.data (CDR bytes)

Messages come in log-time order within each file, files in the order metadata.yaml lists them.
"""

from __future__ import annotations

import heapq
import io
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import breakup_chunk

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


@dataclass(frozen=True)
class DamagedChunk:
    """A chunk whose record or CRC is wrong: where it is and which log times it held."""

    file: Path
    offset: int  # byte offset of the chunk record in the file
    start_time: int  # ns, from the chunk index (outside the damaged bytes)
    end_time: int
    reason: str

    def describe(self) -> str:
        return (f"{self.file.name}: chunk at byte {self.offset} (log time {self.start_time * 1e-9:.3f}-"
                f"{self.end_time * 1e-9:.3f} s) is damaged ({self.reason})")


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
                 stop: int | None = None,
                 on_damaged: Callable[[DamagedChunk], None] | None = None) -> Iterator[BagMessage]:
        """Messages of ``topics`` (all if None) with start <= log_time < stop (ns; None: unbounded).

        Every chunk's CRC is checked. A damaged chunk raises CorruptBagError naming it, after the
        messages of the chunks before it (never garbage); with ``on_damaged`` it is reported to that
        function instead and reading goes on with the next chunk."""
        if not self._open:
            raise BagError("the bag is not open (use `with BagReader(path) as bag:` or open())")
        wanted = None if topics is None else set(topics)
        for f in self.files:
            yield from self._file_messages(f, wanted, start, stop, on_damaged)

    def _file_messages(self, f: Path, wanted: set[str] | None, start: int | None, stop: int | None,
                       on_damaged: Callable[[DamagedChunk], None] | None) -> Iterator[BagMessage]:
        # mcap's own iterator stops at the first bad chunk; reading chunk by chunk lets a caller skip
        # one. Log-time order across overlapping chunks: one heap of chunks (by their start time) and
        # messages, as mcap's reader does.
        summary = self._summary(f)
        channels = {cid: ch.topic for cid, ch in summary.channels.items()
                    if wanted is None or ch.topic in wanted}
        queue: list[tuple] = []
        for index in summary.chunk_indexes:
            if ((stop is not None and index.message_start_time >= stop)
                    or (start is not None and index.message_end_time < start)):
                continue
            if wanted is not None and not any(cid in channels for cid in index.message_index_offsets):
                continue
            heapq.heappush(queue, (index.message_start_time, index.chunk_start_offset, -1, index))
        with f.open("rb") as stream:
            while queue:
                log_time, offset, position, item = heapq.heappop(queue)
                if position >= 0:
                    yield item
                    continue
                try:
                    stream.seek(item.chunk_start_offset + 1 + 8, io.SEEK_SET)
                    records = breakup_chunk(Chunk.read(ReadDataStream(stream)), validate_crc=True)
                except Exception as exc:  # noqa: BLE001 - mcap, zstd, lz4 and struct all raise their own types
                    damage = DamagedChunk(f, item.chunk_start_offset, item.message_start_time,
                                          item.message_end_time, f"{type(exc).__name__}: {exc}")
                    if on_damaged is None:
                        raise CorruptBagError(f"{damage.describe()}; `recover` keeps what precedes the "
                                              "damage, `player --skip-damaged` plays around it") from None
                    on_damaged(damage)
                    continue
                for position, record in enumerate(records):
                    if (isinstance(record, Message) and record.channel_id in channels
                            and (start is None or record.log_time >= start)
                            and (stop is None or record.log_time < stop)):
                        heapq.heappush(queue, (record.log_time, offset, position,
                                               BagMessage(channels[record.channel_id], record.log_time,
                                                          record.data)))
