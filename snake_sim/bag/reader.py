"""Read a rosbag2 MCAP bag (a directory with metadata.yaml, or a bare .mcap file); needs no ROS.

    with BagReader("bags/swim") as bag:
        for m in bag.messages(topics=["/joint_states"], start=t0, stop=t1):
            ...  # m.topic, m.log_time (ns), m.data (CDR bytes)

Messages come in log-time order within each file, files in the order metadata.yaml lists them. A
directory without metadata.yaml (a bag rosbag2 never finished indexing) is read from its .mcap files,
in natural name order, as ``ros2 bag reindex`` would list them. Each topic carries the schema the
file holds (``definition``, ``schema_encoding``), so no interface file on this machine is needed to
decode it.
"""

from __future__ import annotations

import heapq
import io
import re
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk

from snake_sim.bag.errors import BagError, CorruptBagError, NotABagError
from snake_sim.bag.metadata import (
    MCAP_MAGIC,
    BagMetadata,
    FileInformation,
    TopicInformation,
    TopicMetadata,
    read_metadata,
)
from snake_sim.bag.qos import QosProfile, load_qos_list

SERVICE_EVENT_SUFFIX = "/_service_event"  # rosbag2 >= Jazzy records service introspection topics


@dataclass(frozen=True)
class Topic:
    """A recorded topic as the MCAP files describe it."""

    name: str
    type: str  # pkg/msg/Type ('' when the file has no schema for it)
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ""
    message_count: int = 0
    serialization_format: str = "cdr"
    schema_encoding: str = ""  # ros2msg | ros2idl | unknown (rosbag2 found no definition) | ''
    definition: bytes = b""  # the schema's text as the file holds it

    @property
    def is_service_event(self) -> bool:
        """Whether the topic is a service's event topic."""
        return self.name.endswith(SERVICE_EVENT_SUFFIX)


@dataclass(frozen=True)
class BagMessage:
    """One message as read: topic, log time, bytes, publish time."""
    topic: str
    log_time: int  # ns
    data: bytes  # serialized (CDR)
    publish_time: int = 0  # ns; the publisher's source time where the recorder had it


@dataclass(frozen=True)
class DamagedChunk:
    """A chunk whose record or CRC is wrong: where it is and which log times it held."""

    file: Path
    offset: int  # byte offset of the chunk record in the file
    start_time: int  # ns, from the chunk index (outside the damaged bytes)
    end_time: int
    reason: str

    def describe(self) -> str:
        """The damaged chunk in one line."""
        return (f"{self.file.name}: chunk at byte {self.offset} (log time {self.start_time * 1e-9:.3f}-"
                f"{self.end_time * 1e-9:.3f} s) is damaged ({self.reason})")


class BagReader:
    """A bag opened for reading; a context manager. Raises the :mod:`.errors` types, never mcap's."""

    def __init__(self, path: Path | str, use_metadata: bool = True) -> None:
        """``use_metadata=False``: a directory's .mcap files alone, whatever its metadata.yaml says."""
        self.path = Path(path)
        self.use_metadata = use_metadata
        self.metadata: BagMetadata | None = None  # None for a bare .mcap file
        self.files: list[Path] = []
        self.topics: dict[str, Topic] = {}
        self._open = False

    def open(self) -> BagReader:
        """Read the bag's summary (metadata.yaml and each file's index); the reader."""
        if self.path.is_file():
            with self.path.open("rb") as f:
                if f.read(8) != MCAP_MAGIC:
                    raise NotABagError(f"{self.path} is not an MCAP file")
            self.files = [self.path]
        elif self.path.is_dir():
            if self.use_metadata and (self.path / "metadata.yaml").is_file():
                self.metadata = read_metadata(self.path)
                self.files = [self.path / name for name in self.metadata.relative_file_paths]
                missing = [f for f in self.files if not f.is_file()]
                if missing:
                    raise CorruptBagError(f"{missing[0]} is listed in metadata.yaml but missing")
            else:
                self.files = mcap_files(self.path)
        else:
            raise NotABagError(f"{self.path} does not exist")
        listed = {} if self.metadata is None else {
            name: t.topic_metadata.type for name, t in self.metadata.topics.items()}
        self.topics = {}
        self._file_stats = []
        counts: dict[str, int] = {}
        for file in self.files:
            summary = self._summary(file)
            stats = summary.statistics
            self._file_stats.append(stats)
            for channel_id, channel in summary.channels.items():
                schema = summary.schemas.get(channel.schema_id)  # schema id 0: the file has none
                if stats is not None:
                    counts[channel.topic] = (counts.get(channel.topic, 0)
                                             + stats.channel_message_counts.get(channel_id, 0))
                if channel.topic not in self.topics:
                    self.topics[channel.topic] = Topic(
                        channel.topic, schema.name if schema else listed.get(channel.topic, ""),
                        load_qos_list(channel.metadata.get("offered_qos_profiles", "")),
                        channel.metadata.get("topic_type_hash", ""), 0, channel.message_encoding,
                        schema.encoding if schema else "", bytes(schema.data) if schema else b"")
        self.topics = {name: Topic(t.name, t.type, t.offered_qos_profiles, t.type_description_hash,
                                   counts.get(name, 0), t.serialization_format, t.schema_encoding, t.definition)
                       for name, t in self.topics.items()}
        self._open = True
        return self

    @property
    def start_time(self) -> int | None:
        """The bag's earliest log time (ns), from its files' statistics; None where they have none."""
        starts = [s.message_start_time for s in self._file_stats if s is not None and s.message_count]
        return min(starts) if starts else None

    @property
    def custom_data(self) -> dict[str, str]:
        """metadata.yaml's custom_data, else the one in the files' ``rosbag2`` records (written when the
        bag opened and again when it closed), so a bag rebuilt after a crash keeps it."""
        if self.metadata is not None and self.metadata.custom_data:
            return dict(self.metadata.custom_data)
        for f in self.files:
            found = embedded_metadata(f)
            if found is not None and found.custom_data:
                return dict(found.custom_data)
        return {}

    def indexed_metadata(self) -> BagMetadata:
        """The bag's metadata rebuilt from the files alone (what ``ros2 bag reindex`` writes)."""
        if not self._open:
            raise BagError("the bag is not open (use `with BagReader(path) as bag:` or open())")
        files = []
        for f, stats in zip(self.files, self._file_stats, strict=True):
            start, end, count = ((stats.message_start_time, stats.message_end_time, stats.message_count)
                                 if stats is not None and stats.message_count else (0, 0, 0))
            files.append(FileInformation(f.name, start, end - start, count))
        used = [f for f in files if f.message_count]
        start = min((f.starting_time_ns for f in used), default=0)
        end = max((f.starting_time_ns + f.duration_ns for f in used), default=0)
        embedded = next((m for m in map(embedded_metadata, self.files) if m is not None), None)
        return BagMetadata(
            duration_ns=end - start, starting_time_ns=start, message_count=sum(f.message_count for f in files),
            topics_with_message_count=[
                TopicInformation(TopicMetadata(t.name, t.type, t.serialization_format, list(t.offered_qos_profiles),
                                               t.type_description_hash), t.message_count)
                for t in self.topics.values()],
            relative_file_paths=[f.path for f in files], files=files, custom_data=self.custom_data,
            ros_distro=(embedded.ros_distro if embedded and embedded.ros_distro else "jazzy"))

    @staticmethod
    def _summary(f: Path):
        try:
            with f.open("rb") as stream:
                if stream.read(8) != MCAP_MAGIC:
                    raise NotABagError(f"{f} is not an MCAP file")
                stream.seek(0)
                summary = make_reader(stream).get_summary()
                if summary is not None:
                    check_summary(f, stream, summary)
        except (McapError, ValueError, EOFError, OSError, KeyError, struct.error) as exc:
            raise CorruptBagError(f"{f} cannot be read ({exc}); if the recorder was killed, run `recover`") from None
        if summary is None:
            raise CorruptBagError(f"{f} has no summary (unfinished?); run `recover` on the bag")
        return summary

    def close(self) -> None:
        """Stop reading."""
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
        if not summary.chunk_indexes and summary.statistics is not None and summary.statistics.message_count:
            yield from self._unchunked_messages(f, channels, start, stop)
            return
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
                                                          record.data, record.publish_time)))

    @staticmethod
    def _unchunked_messages(f: Path, channels: dict[int, str], start: int | None,
                            stop: int | None) -> Iterator[BagMessage]:
        """A file written without chunks (an MCAP option rosbag2 allows): messages sit in the data
        section; read them in one pass, ordered by log time."""
        found = []
        with f.open("rb") as stream:
            try:
                for position, record in enumerate(StreamReader(stream, validate_crcs=True).records):
                    if (isinstance(record, Message) and record.channel_id in channels
                            and (start is None or record.log_time >= start)
                            and (stop is None or record.log_time < stop)):
                        found.append((record.log_time, position, BagMessage(
                            channels[record.channel_id], record.log_time, record.data, record.publish_time)))
            except Exception as exc:  # noqa: BLE001 - any decoding failure is the file's
                raise CorruptBagError(f"{f} cannot be read ({type(exc).__name__}: {exc})") from None
        found.sort(key=lambda item: item[:2])
        for _t, _p, message in found:
            yield message


_FOOTER = struct.Struct("<BQQQI")  # opcode, record length, summary_start, summary_offset_start, summary_crc
_FOOTER_OPCODE, _CHUNK_OPCODE = 0x02, 0x06


def check_summary(f: Path, stream, summary) -> None:
    """CorruptBagError unless the summary section is what the file holds: its CRC (the footer's
    summary_crc, when the writer set one) and every chunk index pointing at a chunk record, as many as
    the statistics count. The mcap reader skips a record it cannot parse there, so one damaged byte
    would silently drop a chunk's messages from every reader that trusts the index."""
    size = stream.seek(0, io.SEEK_END)
    stream.seek(size - len(MCAP_MAGIC) - _FOOTER.size)
    opcode, length, summary_start, _offsets, crc = _FOOTER.unpack(stream.read(_FOOTER.size))
    damaged = f"{f}: the summary section is damaged ({{}}); `recover` rebuilds the file from its chunks"
    if opcode != _FOOTER_OPCODE or length != _FOOTER.size - 9:
        raise CorruptBagError(damaged.format("no footer record"))
    if crc and summary_start:
        stream.seek(summary_start)
        covered = stream.read(size - len(MCAP_MAGIC) - 4 - summary_start)  # up to the CRC field itself
        if zlib.crc32(covered) != crc:
            raise CorruptBagError(damaged.format("CRC mismatch"))
    stats = summary.statistics
    if stats is not None and stats.chunk_count != len(summary.chunk_indexes):
        raise CorruptBagError(damaged.format(f"{len(summary.chunk_indexes)} chunk indexes for {stats.chunk_count} "
                                             "chunks"))
    for index in summary.chunk_indexes:
        stream.seek(index.chunk_start_offset)
        if stream.read(1) != bytes([_CHUNK_OPCODE]):
            raise CorruptBagError(damaged.format(f"a chunk index points at offset {index.chunk_start_offset}, "
                                                 "where no chunk starts"))


def natural_key(path: Path) -> list:
    """A file name's sort key with its numbers as numbers (bag_2 before bag_10)."""
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def mcap_files(bag_dir: Path) -> list[Path]:
    """A bag directory's .mcap files in natural order (``b_2`` before ``b_10``)."""
    files = sorted(bag_dir.glob("*.mcap"), key=natural_key)
    if not files:
        raise NotABagError(f"{bag_dir} has no metadata.yaml and no .mcap file: not a rosbag2 bag")
    return files


def embedded_metadata(f: Path) -> BagMetadata | None:
    """The last readable ``rosbag2`` metadata record of an MCAP file (None: there is none). rosbag2
    Jazzy stores the bag information there; older bags stored only ``ROS_DISTRO``."""

    found = None
    try:
        with f.open("rb") as stream:
            records = list(make_reader(stream).iter_metadata())
    except Exception:  # noqa: BLE001 - an unfinished file has no metadata index: nothing to offer
        return None
    for record in records:
        if record.name != "rosbag2":
            continue
        text = record.metadata.get("serialized_metadata", "")
        try:
            found = BagMetadata.from_dict(yaml.safe_load(text)) if text else found
        except (yaml.YAMLError, ValueError, KeyError, TypeError, AttributeError):
            continue
    return found
