"""Rebuild a bag after the recorder died without finishing (SIGKILL, power loss).

Reads each MCAP file of the bag record by record until the first unreadable one (in practice the
chunk that was being written), then writes a new, finished file with every message read so far and
a fresh metadata.yaml. The original file is kept next to it as ``<name>.mcap.unfinished`` (a later
recovery keeps its own original as ``.unfinished.1``, ``.2``, ...: no run destroys the only copy).
"""

from __future__ import annotations

import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import yaml
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

from .errors import BagError, CorruptBagError, NotABagError
from .metadata import MCAP_MAGIC
from .qos import load_qos_list
from .writer import BagWriter


@dataclass
class RecoveryReport:
    bag: Path
    files: list[str]
    messages: int
    complete: bool  # the files were already finished (nothing had to be dropped)


def read_records(path: Path) -> tuple[dict[int, Schema], dict[int, Channel], list[Message], dict, bool]:
    """Schemas, channels, messages and rosbag2 custom data readable from ``path``; whether it ended cleanly."""
    with path.open("rb") as f:
        if f.read(8) != MCAP_MAGIC:
            raise NotABagError(f"{path} is not an MCAP file")
        f.seek(0)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        messages: list[Message] = []
        custom: dict = {}
        complete = False
        try:
            for record in StreamReader(f, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    messages.append(record)
                elif isinstance(record, Metadata) and record.name == "rosbag2":
                    info = yaml.safe_load(record.metadata.get("serialized_metadata", "")) or {}
                    custom = info.get("custom_data") or {}
            complete = True
        except Exception:  # noqa: BLE001 - an unfinished tail is an arbitrary prefix of a record: any decoding error
            pass  # everything before it has been collected
        return schemas, channels, messages, custom, complete


def kept_aside_name(path: Path) -> Path:
    """``<name>.unfinished``, or the first free ``<name>.unfinished.N``."""
    candidate, k = path.with_name(path.name + ".unfinished"), 0
    while candidate.exists():
        k += 1
        candidate = path.with_name(f"{path.name}.unfinished.{k}")
    return candidate


def _bag_files(bag: Path) -> list[Path]:
    if bag.is_file():
        return [bag]
    if not bag.is_dir():
        raise NotABagError(f"{bag} does not exist")
    files = sorted(bag.glob("*.mcap"), key=lambda p: [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)])
    if not files:
        raise NotABagError(f"{bag} contains no .mcap file")
    return files


def _write_recovered(target: Path, custom: dict, readable: list) -> None:
    writer = BagWriter(target, custom_data={str(k): str(v) for k, v in custom.items()})
    for schemas, channels, messages in readable:
        for channel in channels.values():
            schema = schemas.get(channel.schema_id)
            if schema is None:
                continue
            qos = load_qos_list(channel.metadata.get("offered_qos_profiles", ""))
            writer.add_topic(channel.topic, schema.name, qos, channel.metadata.get("topic_type_hash") or None,
                             definition=schema.data)
        for m in sorted(messages, key=lambda m: m.log_time):
            channel = channels.get(m.channel_id)
            if channel is not None and channel.topic in writer.info.topics:
                writer.write(channel.topic, m.log_time, m.data, m.publish_time)
    writer.close()


def recover(bag: Path | str) -> RecoveryReport:
    """Make ``bag`` (a bag directory) readable again; returns what was kept."""
    bag = Path(bag)
    if bag.is_file():
        raise BagError(f"give the bag directory, not the file ({bag.parent})")
    files = _bag_files(bag)
    tmp = bag.with_name(bag.name + ".recovering")
    if tmp.exists():
        raise BagError(f"{tmp} exists (an earlier recovery was interrupted); remove it first")
    total, all_complete = 0, True
    custom: dict = {}
    readable = []
    for path in files:
        schemas, channels, messages, file_custom, complete = read_records(path)
        custom = custom or file_custom
        readable.append((schemas, channels, messages))
        all_complete &= complete
        total += len(messages)
    if not any(channels for _, channels, _ in readable):
        raise CorruptBagError(f"nothing recoverable in {bag}: no channel record could be read")
    try:
        _write_recovered(tmp / bag.name, custom, readable)
    except OSError as exc:  # a full disk: nothing of the original has been touched yet
        shutil.rmtree(tmp, ignore_errors=True)
        try:
            free = f"{shutil.disk_usage(bag.parent).free} bytes free"
        except OSError:
            free = "free space unknown"
        raise BagError(f"cannot write the recovered bag next to {bag}: {exc.strerror or exc} ({free}); "
                       "the original files are untouched") from None
    for path in files:
        os.replace(path, kept_aside_name(path))
    for produced in sorted((tmp / bag.name).iterdir()):
        target = bag / produced.name
        os.replace(produced, target)
    (tmp / bag.name).rmdir()
    tmp.rmdir()
    return RecoveryReport(bag=bag, files=[f.name for f in sorted(bag.glob("*.mcap"))], messages=total,
                          complete=all_complete)


def main(argv: list[str] | None = None) -> int:
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="recover", description="Rebuild an unfinished bag (recorder killed).")
    parser.add_argument("bag", type=Path, help="bag directory")
    args = parser.parse_args(argv)
    try:
        report = recover(args.bag)
    except BagError as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 2
    state = "was already complete; rewritten" if report.complete else "recovered up to the unfinished chunk"
    print(f"recover: {report.bag}: {report.messages} messages {state}; files {', '.join(report.files)}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
