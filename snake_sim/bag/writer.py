"""Write a bag exactly as rosbag2's MCAP storage does: ``BAG/BAG_0.mcap`` + ``BAG/metadata.yaml`` (v9).

MCAP profile ``ros2``; one ``ros2msg`` schema per type (full concatenated definition); one channel
per topic (``cdr``) with metadata ``offered_qos_profiles`` and ``topic_type_hash``; zstd chunks
with message indexes and a summary; a metadata record ``rosbag2`` holding the bag information, written
when each file opens (with the custom data known then) and again when it closes, as rosbag2 does, so
that a file whose recorder was killed still carries its custom data for :mod:`.recover`. The
chunk size is small by default (64 KiB) so that a crash loses little (see :mod:`.recover`); the
file is written unbuffered so that every finished chunk is on disk.
"""

from __future__ import annotations

import os
import struct
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType
from mcap.writer import Writer as _LibraryWriter

from snake_sim.bag import msgdefs
from snake_sim.bag.errors import BagError, UnknownTypeError
from snake_sim.bag.metadata import BagMetadata, FileInformation, TopicInformation, TopicMetadata, write_metadata
from snake_sim.bag.qos import QosProfile, dump_qos_list

DEFAULT_CHUNK_SIZE = 64 * 1024
# rosbag2's MCAP storage presets (--storage-preset-profile), as far as the mcap Python writer goes: it
# has one zstd level and always writes chunks (the reader, recover and play need them), so "none" and
# "zstd_fast" are rosbag2's default zstd chunks, "zstd_small" the same in larger chunks (better ratio,
# more lost when a recorder is killed), "fastwrite" uncompressed chunks.
STORAGE_PRESETS = {"none": ("zstd", 1), "zstd_fast": ("zstd", 1), "zstd_small": ("zstd", 16), "fastwrite": ("none", 1)}
_COMPRESSION = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}


@dataclass
class TopicInfo:
    """A topic to record: name, type, QoS, type hash, definition and encodings."""
    name: str
    type: str  # pkg/msg/Type
    offered_qos_profiles: list[QosProfile]
    type_description_hash: str
    serialization_format: str = "cdr"
    message_count: int = 0
    definition: bytes | None = None  # the schema's text; None: ros2msg from the installed .msg files
    schema_encoding: str = "ros2msg"


@dataclass
class FileInfo:
    """One storage file being written: its path, time span and message count."""
    path: str
    starting_time: int | None = None
    end_time: int | None = None
    message_count: int = 0

    def add(self, t: int) -> None:
        """A message at log time t."""
        self.starting_time = t if self.starting_time is None else min(self.starting_time, t)
        self.end_time = t if self.end_time is None else max(self.end_time, t)
        self.message_count += 1


@dataclass
class BagInfo:
    """The bag's metadata, built up as messages are written."""

    topics: dict[str, TopicInfo] = field(default_factory=dict)
    files: list[FileInfo] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)

    def metadata(self) -> BagMetadata:
        """The bag's metadata as written so far."""
        starts = [f.starting_time for f in self.files if f.starting_time is not None]
        ends = [f.end_time for f in self.files if f.end_time is not None]
        start, end = (min(starts), max(ends)) if starts else (0, 0)
        return BagMetadata(
            duration_ns=end - start, starting_time_ns=start, message_count=sum(f.message_count for f in self.files),
            topics_with_message_count=[
                TopicInformation(TopicMetadata(t.name, t.type, t.serialization_format, list(t.offered_qos_profiles),
                                               t.type_description_hash), t.message_count)
                for t in self.topics.values()],
            relative_file_paths=[f.path for f in self.files],
            files=[FileInformation(f.path, f.starting_time or 0, (f.end_time or 0) - (f.starting_time or 0),
                                   f.message_count) for f in self.files],
            custom_data=dict(self.custom_data))


class _UnbufferedFile:
    """Every write goes straight to the file descriptor, so each finished chunk survives a SIGKILL.

    (mcap's Writer would wrap a raw file in a BufferedWriter and never flush it.)"""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._position = 0

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            written = os.write(self._fd, view)
            view = view[written:]
        self._position += len(data)
        return len(data)

    def tell(self) -> int:
        return self._position

    def flush(self) -> None:
        pass

    def close(self) -> None:
        os.close(self._fd)


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log time, publish time


class _RawRecord:
    """A record already serialised: the library's summary writer calls ``write(builder)`` on it."""

    __slots__ = ("data",)

    def __init__(self, data: bytes) -> None:
        self.data = data

    def write(self, builder: RecordBuilder) -> None:
        builder.write(self.data)


class SpilledChunkIndexes(list):
    """The library writer's list of chunk indexes, kept in an unlinked file beside the bag instead of
    in memory: each index is serialised when its chunk closes and read back once, when the summary is
    written. As objects they cost about 2.5 kB a chunk with a swim's two dozen channels, a recorder's
    only memory that grew with the run (gigabytes a day at 1 kHz); so the recorder's memory stays flat."""

    def __init__(self, directory: Path) -> None:
        super().__init__()
        self._file = tempfile.TemporaryFile(dir=directory, prefix=".chunk-index-")
        self._count = 0

    def append(self, index) -> None:
        """Write one index record."""
        builder = RecordBuilder()
        index.write(builder)
        self._file.write(builder.end())
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def __bool__(self) -> bool:
        return self._count > 0

    def __iter__(self):
        self._file.flush()
        self._file.seek(0)
        try:
            for _ in range(self._count):
                head = self._file.read(9)
                yield _RawRecord(head + self._file.read(struct.unpack_from("<Q", head, 1)[0]))
        finally:
            self._file.seek(0, os.SEEK_END)

    def close(self) -> None:
        """Close the spill file."""
        self._file.close()


class McapWriter(_LibraryWriter):
    """The ``mcap`` library's writer with the message record written in one piece into its chunk.

    The library's ``add_message`` builds a record object and writes it field by field, a large share of
    the recorder's budget per message at 1 kHz. This one does the same bookkeeping (statistics, the
    chunk's time range and message index) and writes the same bytes (tested against the library's own
    path) with one write. It reaches into the
    library's private state; where that is not what it expects (another version), or chunking is
    off, it uses the library's method."""

    def __init__(self, *args, spill_dir: Path | None = None, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._spilled: SpilledChunkIndexes | None = None
        if spill_dir is not None and getattr(self, "_Writer__chunk_indices", None) == []:
            self._spilled = self._Writer__chunk_indices = SpilledChunkIndexes(spill_dir)
        chunk = getattr(self, "_Writer__chunk_builder", None)
        self._fast = (chunk is not None and hasattr(self, "_Writer__statistics")
                      and hasattr(self, "_Writer__maybe_finalize_chunk")
                      and all(hasattr(chunk, a) for a in ("num_messages", "message_start_time", "message_end_time",
                                                           "message_indices", "record_writer"))
                      and hasattr(chunk.record_writer, "_buffer"))

    def finish(self) -> None:
        """Write the summary and close, whatever happens to the spilled indexes."""
        try:
            super().finish()
        finally:
            if self._spilled is not None:
                self._spilled.close()

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """A message into the current chunk (the fast path frames it directly)."""
        if not self._fast:
            return super().add_message(channel_id=channel_id, log_time=log_time, data=data,
                                       publish_time=publish_time, sequence=sequence)
        stats = self._Writer__statistics  # type: ignore[attr-defined]  # mcap's private state
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        chunk = self._Writer__chunk_builder  # type: ignore[attr-defined]
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        buffer = chunk.record_writer._buffer
        index.records.append((log_time, buffer.tell()))
        chunk.num_messages += 1
        buffer.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time))
        buffer.write(data)
        self._Writer__maybe_finalize_chunk()  # type: ignore[attr-defined]


def describe_topic(name: str, type_name: str, offered_qos_profiles: list[QosProfile], type_hash: str | None = None,
                   definition: bytes | None = None, schema_encoding: str = "ros2msg",
                   serialization_format: str = "cdr") -> TopicInfo:
    """A topic to record, checked (BagError, UnknownTypeError). Without ``definition`` its ros2msg text
    comes from the installed interface files; without ``type_hash`` the hash does, and with a definition
    given (a copied bag) a type that is not installed keeps an empty hash, as rosbag2 stores one it
    cannot know."""
    msgdefs.split_type(type_name)
    if type_hash is None:
        try:
            type_hash = msgdefs.type_hash(type_name)
        except (UnknownTypeError, OSError, ValueError, KeyError):
            if definition is None:
                raise
            type_hash = ""
    return TopicInfo(name, type_name, offered_qos_profiles, type_hash, serialization_format,
                     definition=definition, schema_encoding=schema_encoding)


class BagWriter:
    """A rosbag2 MCAP bag being written. ``close()`` (or the context manager) finalises it."""

    def __init__(self, bag_dir: Path | str, chunk_size: int = DEFAULT_CHUNK_SIZE, max_file_size: int = 0,
                 max_file_duration_ns: int = 0, custom_data: dict[str, str] | None = None,
                 compression: str = "zstd") -> None:
        self.dir = Path(bag_dir)
        if self.dir.exists() and any(self.dir.iterdir()):
            raise BagError(f"{self.dir} already exists and is not empty")
        if chunk_size < 1024:
            raise BagError(f"chunk size must be at least 1 KiB, got {chunk_size}")
        if compression not in _COMPRESSION:
            raise BagError(f"chunk compression must be one of {', '.join(_COMPRESSION)}, got {compression!r}")
        self.compression = _COMPRESSION[compression]
        created = not self.dir.exists()
        self.dir.mkdir(parents=True, exist_ok=True)
        self.chunk_size = chunk_size
        self.max_file_size = max_file_size
        self.max_file_duration_ns = max_file_duration_ns
        self.info = BagInfo(custom_data=dict(custom_data or {}))
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence: dict[str, int] = {}
        self._stream: _UnbufferedFile | None = None
        self._mcap: McapWriter | None = None
        self._written = 0
        try:
            self._open_file()
        except OSError:  # a full disk before the first byte: leave nothing behind that blocks a retry
            for f in self.dir.glob("*.mcap"):
                f.unlink(missing_ok=True)
            if created:
                self.dir.rmdir()
            raise

    # --- files ------------------------------------------------------------------------------------
    def _open_file(self) -> None:
        name = f"{self.dir.name}_{len(self.info.files)}.mcap"
        self._stream = stream = _UnbufferedFile(self.dir / name)
        self._mcap = McapWriter(stream, chunk_size=self.chunk_size, compression=self.compression,
                                spill_dir=self.dir)
        self._mcap.start(profile="ros2", library="underwater_snake rosbag2-compatible writer")
        self.info.files.append(FileInfo(path=name))
        self._schemas.clear()
        self._channels.clear()
        self._written = 0
        for topic in self.info.topics.values():
            self._register(topic)
        self._write_bag_information()

    def _writer(self) -> McapWriter:
        if self._mcap is None:
            raise BagError("bag is closed")
        return self._mcap

    def _write_bag_information(self) -> None:
        self._writer().add_metadata("rosbag2", {"serialized_metadata": self.info.metadata().yaml_text(outer_key=False)})

    def _close_file(self) -> None:
        if self._mcap is None:
            return
        self._write_bag_information()
        self._mcap.finish()
        if self._stream is not None:
            self._stream.close()
        self._mcap = self._stream = None

    def _register(self, topic: TopicInfo) -> None:
        if topic.type not in self._schemas:
            data = topic.definition if topic.definition is not None else msgdefs.full_definition(topic.type).encode()
            self._schemas[topic.type] = self._writer().register_schema(name=topic.type, encoding=topic.schema_encoding,
                                                                   data=data)
        self._channels[topic.name] = self._writer().register_channel(
            topic=topic.name, message_encoding=topic.serialization_format, schema_id=self._schemas[topic.type],
            metadata={"offered_qos_profiles": dump_qos_list(topic.offered_qos_profiles),
                      "topic_type_hash": topic.type_description_hash})

    # --- public -----------------------------------------------------------------------------------
    def add_topic(self, name: str, type_name: str, offered_qos_profiles: list[QosProfile],
                  type_hash: str | None = None, definition: bytes | None = None,
                  schema_encoding: str = "ros2msg", serialization_format: str = "cdr") -> None:
        """A topic to record (:func:`describe_topic`); a topic already added stays as it is."""
        if name not in self.info.topics:
            self.add_topic_info(describe_topic(name, type_name, offered_qos_profiles, type_hash, definition,
                                               schema_encoding, serialization_format))

    def add_topic_info(self, topic: TopicInfo) -> None:
        """A topic :func:`describe_topic` has checked."""
        if topic.name in self.info.topics:
            return
        self.info.topics[topic.name] = topic
        self._sequence[topic.name] = 0
        self._register(topic)

    def write(self, topic: str, log_time: int, data: bytes, publish_time: int | None = None) -> None:
        """One message of ``topic``; a new file first when the size or duration limit is reached."""
        if self._mcap is None:
            raise BagError("bag is closed")
        current = self.info.files[-1]
        if current.message_count and (
                (self.max_file_size and self._written >= self.max_file_size)
                or (self.max_file_duration_ns and current.starting_time is not None
                    and log_time - current.starting_time >= self.max_file_duration_ns)):
            self._close_file()
            self._open_file()
            current = self.info.files[-1]
        self._mcap.add_message(channel_id=self._channels[topic], log_time=log_time, data=data,
                               publish_time=log_time if publish_time is None else publish_time,
                               sequence=self._sequence[topic])
        self._sequence[topic] += 1
        self._written += len(data) + 31
        self.info.topics[topic].message_count += 1
        current.add(log_time)

    def split(self) -> None:
        """Finish the current file and go on in the next one (``<bag>_<k+1>.mcap``)."""
        if self._mcap is None:
            raise BagError("bag is closed")
        if self.info.files[-1].message_count:
            self._close_file()
            self._open_file()

    def close(self) -> Path:
        """Finish the MCAP file and write metadata.yaml; returns the bag directory."""
        self._close_file()
        write_metadata(self.dir, self.info.metadata())
        return self.dir

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
