"""Make a bag readable again: what ``ros2 bag reindex`` and rosbag2's recovery do, without ROS.

- Every file finished (a summary, every chunk's CRC right): only ``metadata.yaml`` is rebuilt from the
  files (reindex; a bag without metadata.yaml, or with a stale one). The files are not touched.
- A file the recorder never finished (SIGKILL, power loss) is read record by record up to the first
  unreadable one (the chunk being written), a finished file with damaged chunks chunk by chunk around
  them; either is rewritten with everything readable, with the schemas the file holds (no interface
  file needed) and the custom data of its ``rosbag2`` record. The original is kept as
  ``<name>.mcap.unfinished`` (``.unfinished.1``, ... on later runs: no run overwrites one).

Atomic: the new files are written in ``<bag>.recovering/`` beside the bag and moved in at the end; that
scratch directory is removed on every exit path, and a run killed while moving files in is finished by
the next run (a marker lists what was complete). Running it again on a recovered bag changes nothing.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from snake_sim.bag.errors import BagError, CorruptBagError, NotABagError
from snake_sim.bag.metadata import MCAP_MAGIC, BagMetadata, read_metadata, write_metadata
from snake_sim.bag.qos import load_qos_list
from snake_sim.bag.reader import BagReader, DamagedChunk, mcap_files
from snake_sim.bag.writer import BagWriter
from snake_sim.cli.progress import progress

READY = "READY"  # in the scratch directory: the rebuilt files are complete, one name per line


@dataclass
class RecoveryReport:
    """What recovery did: the files, messages, rebuilt files, damaged chunks and dropped topics."""
    bag: Path
    files: list[str]
    messages: int  # messages in the bag after recovery
    complete: bool  # every file was already finished: only metadata.yaml was rebuilt
    rebuilt: list[str] = field(default_factory=list)  # files rewritten (their originals kept aside)
    dropped_topics: list[str] = field(default_factory=list)  # channels with no schema and no known type
    damaged_chunks: int = 0


def kept_aside_name(path: Path) -> Path:
    """``<name>.unfinished``, or the first free ``<name>.unfinished.N``."""
    candidate, k = path.with_name(path.name + ".unfinished"), 0
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.name}.unfinished.{k}")
    return candidate


def file_state(path: Path) -> tuple[bool, list[DamagedChunk]]:
    """(whether the file has a readable summary, its damaged chunks)."""
    damaged: list[DamagedChunk] = []
    try:
        with BagReader(path) as reader:
            for _ in reader.messages(on_damaged=damaged.append):
                pass
    except CorruptBagError:
        return False, damaged
    return True, damaged


def _custom_data_from_records(path: Path) -> dict[str, str]:
    """custom_data of the last ``rosbag2`` record readable from the start of the file (the one written
    at open survives a crash)."""
    custom: dict[str, str] = {}
    with path.open("rb") as f:
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Metadata) and record.name == "rosbag2":
                    try:
                        info = BagMetadata.from_dict(yaml.safe_load(record.metadata.get("serialized_metadata", "")))
                    except (yaml.YAMLError, ValueError, TypeError, KeyError, AttributeError):
                        continue
                    custom = info.custom_data or custom
        except Exception:  # noqa: BLE001 - the unfinished tail: everything before it has been seen
            pass
    return custom


def rebuilt_file(scratch: Path, name: str) -> Path:
    """Where the rebuilt copy of bag file ``name`` is written (a BagWriter directory of its own)."""
    stem = Path(name).stem
    return scratch / stem / f"{stem}_0.mcap"


class _Rebuild:
    """One bag file rewritten from what is readable in the original."""

    def __init__(self, original: Path, scratch: Path, listed_types: dict[str, str], custom: dict[str, str]) -> None:
        self.original = original
        self.writer = BagWriter(rebuilt_file(scratch, original.name).parent, custom_data=custom)
        self.listed_types = listed_types
        self.dropped: set[str] = set()
        self.messages = 0

    def add_channel(self, channel: Channel, schema: Schema | None) -> None:
        type_name = schema.name if schema is not None else self.listed_types.get(channel.topic, "")
        if not type_name:
            self.dropped.add(channel.topic)
            return
        self.writer.add_topic(channel.topic, type_name,
                              load_qos_list(channel.metadata.get("offered_qos_profiles", "")),
                              channel.metadata.get("topic_type_hash", ""),
                              definition=bytes(schema.data) if schema is not None else b"",
                              schema_encoding=schema.encoding if schema is not None else "unknown",
                              serialization_format=channel.message_encoding or "cdr")

    def write(self, topic: str, log_time: int, data: bytes, publish_time: int) -> None:
        if topic in self.writer.info.topics:
            self.writer.write(topic, log_time, data, publish_time)
            self.messages += 1

    def from_stream(self, bar) -> None:
        """Record by record up to the first unreadable one."""
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        with self.original.open("rb") as f:
            if f.read(8) != MCAP_MAGIC:
                raise NotABagError(f"{self.original} is not an MCAP file")
            f.seek(0)
            reported = 0
            try:
                for record in StreamReader(f, validate_crcs=True).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                        self.add_channel(record, schemas.get(record.schema_id))
                    elif isinstance(record, Message) and record.channel_id in channels:
                        self.write(channels[record.channel_id].topic, record.log_time, record.data,
                                   record.publish_time)
                        if self.messages % 2000 == 0:
                            position = f.tell()
                            bar.update(position - reported)
                            reported = position
            except Exception:  # noqa: BLE001 - an unfinished tail is an arbitrary prefix of a record
                pass  # everything before it has been written

    def around_damage(self, damaged: list) -> None:
        """A finished file with damaged chunks: every other chunk's messages."""
        with BagReader(self.original) as reader:
            for topic in reader.topics.values():
                if not topic.type:
                    self.dropped.add(topic.name)
                    continue
                self.writer.add_topic(topic.name, topic.type, topic.offered_qos_profiles,
                                      topic.type_description_hash, definition=topic.definition,
                                      schema_encoding=topic.schema_encoding or "unknown",
                                      serialization_format=topic.serialization_format)
            for m in reader.messages(on_damaged=damaged.append):
                self.write(m.topic, m.log_time, m.data, m.publish_time)

    def close(self) -> None:
        self.writer.close()


def _finish_moves(bag: Path, scratch: Path) -> list[str]:
    """Move the rebuilt files in (originals kept aside first); what was moved. Safe to repeat."""
    names = [n for n in (scratch / READY).read_text().splitlines() if n]
    for name in names:
        produced = rebuilt_file(scratch, name)
        if not produced.exists():
            continue  # moved in by the run that was killed
        original = bag / name
        if original.exists():
            os.replace(original, kept_aside_name(original))
        os.replace(produced, original)
    return names


def _listed_types(bag: Path) -> dict[str, str]:
    try:
        return {name: t.topic_metadata.type for name, t in read_metadata(bag).topics.items()}
    except NotABagError:
        return {}


def _listed_custom_data(bag: Path) -> dict[str, str]:
    try:
        return dict(read_metadata(bag).custom_data)
    except NotABagError:
        return {}


def _reindex(bag: Path, custom: dict[str, str]) -> BagMetadata:
    """metadata.yaml rebuilt from the files alone (custom data from their rosbag2 records), with
    ``custom`` instead when metadata.yaml had one."""
    with BagReader(bag, use_metadata=False) as reader:
        meta = reader.indexed_metadata()
    if custom:
        meta = dataclasses.replace(meta, custom_data=dict(custom))
    write_metadata(bag, meta)
    return meta


def recover(bag: Path | str, show_progress: bool = False) -> RecoveryReport:
    """Make ``bag`` (a bag directory) readable again; returns what was done."""
    bag = Path(bag)
    if bag.is_file():
        raise BagError(f"give the bag directory, not the file ({bag.parent})")
    if not bag.is_dir():
        raise NotABagError(f"{bag} does not exist")
    scratch = bag.with_name(bag.name + ".recovering")
    custom = _listed_custom_data(bag)
    if scratch.exists():
        if (scratch / READY).is_file():  # killed while moving the rebuilt files in: finish that
            rebuilt = _finish_moves(bag, scratch)
            shutil.rmtree(scratch, ignore_errors=True)
            meta = _reindex(bag, custom)
            return RecoveryReport(bag, meta.relative_file_paths, meta.message_count, False, rebuilt)
        shutil.rmtree(scratch)  # killed while writing: nothing of the bag was touched
    files = mcap_files(bag)
    states = {f: file_state(f) for f in files}
    broken = [f for f, (finished, damaged) in states.items() if not finished or damaged]
    if not broken:
        meta = _reindex(bag, custom)
        return RecoveryReport(bag, meta.relative_file_paths, meta.message_count, True)
    report = RecoveryReport(bag, [], 0, False)
    try:
        _rebuild_all(broken, states, scratch, _listed_types(bag), custom, report, show_progress)
        (scratch / READY).write_text("".join(f"{f.name}\n" for f in broken))
    except OSError as exc:  # a full disk: nothing of the original has been touched yet
        shutil.rmtree(scratch, ignore_errors=True)
        try:
            free = f"{shutil.disk_usage(bag.parent).free} bytes free"
        except OSError:
            free = "free space unknown"
        raise BagError(f"cannot write the recovered bag next to {bag}: {exc.strerror or exc} ({free}); "
                       "the original files are untouched") from None
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    report.rebuilt = _finish_moves(bag, scratch)
    shutil.rmtree(scratch, ignore_errors=True)
    meta = _reindex(bag, custom)
    report.files, report.messages = meta.relative_file_paths, meta.message_count
    return report


def _rebuild_all(broken: list[Path], states: dict, scratch: Path, listed: dict, custom: dict | None,
                 report: RecoveryReport, show_progress: bool) -> None:
    """Rebuild each broken file into ``scratch`` (around damaged chunks, or from the stream of an
    unfinished one), counting into ``report``; CorruptBagError when a file holds nothing to recover."""
    done = 0
    with progress(sum(f.stat().st_size for f in broken), "recover", unit="B", unit_scale=True,
                  enabled=show_progress) as bar:
        for f in broken:
            finished, _ = states[f]
            rebuild = _Rebuild(f, scratch, listed, custom or _custom_data_from_records(f))
            try:
                if finished:
                    damaged: list[DamagedChunk] = []
                    rebuild.around_damage(damaged)
                    report.damaged_chunks += len(damaged)
                else:
                    rebuild.from_stream(bar)
            finally:
                rebuild.close()
            done += f.stat().st_size
            bar.update(done - bar.n)
            report.dropped_topics += sorted(rebuild.dropped)
            if not rebuild.writer.info.topics:
                raise CorruptBagError(f"nothing recoverable in {f}: no channel record could be read")


def main(argv: list[str] | None = None) -> int:
    """``snake-bag recover``: the exit code (2 with one line for a bag it cannot recover)."""
    parser = argparse.ArgumentParser(prog="snake-bag recover",
                                     description="Rebuild an unfinished bag (recorder killed) "
                                     "or its metadata.yaml (reindex).")
    parser.add_argument("bag", type=Path, help="bag directory")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    try:
        report = recover(args.bag, show_progress=not args.no_progress)
    except BagError as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a read-only bag: files are only ever written beside the originals first
        where = f" ({exc.filename})" if exc.filename else ""
        print(f"recover: cannot write in {args.bag}: {exc.strerror or exc}{where}; the original files are untouched",
              file=sys.stderr)
        return 2
    if report.complete:
        state = "every file was complete; metadata.yaml rebuilt from them"
    else:
        state = (f"rebuilt {', '.join(report.rebuilt)} from everything readable (originals kept as *.unfinished*)"
                 + (f", {report.damaged_chunks} damaged chunk(s) left out" if report.damaged_chunks else ""))
    print(f"recover: {report.bag}: {report.messages} messages; {state}; files {', '.join(report.files)}")
    for topic in report.dropped_topics:
        print(f"recover: {topic}: no schema in the file and no type in metadata.yaml; left out", file=sys.stderr)
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
