"""``snake-bag info BAG``: what ``ros2 bag info`` prints (Jazzy's fields and layout), without ROS.

Files, bag size, storage id, ROS distro, duration, start, end, message count, the topic table (type,
count, serialization format) and the recorded services (rosbag2 >= Jazzy records service events on
``<service>/_service_event`` topics; they are listed as services, as ``ros2 bag info`` does). Reads
metadata.yaml when there is one, else the files themselves.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from snake_sim.bag.errors import BagError
from snake_sim.bag.metadata import BagMetadata
from snake_sim.bag.reader import SERVICE_EVENT_SUFFIX, BagReader

INDENT = " " * 19  # rosbag2 aligns every value after "Topic information: "


def human_size(size: int) -> str:
    """1.5 KiB, 24.0 MiB, ... (rosbag2's format_file_size)."""
    value, units = float(size), ["B", "KiB", "MiB", "GiB", "TiB"]
    for unit in units:
        if value < 1024 or unit == units[-1]:
            return f"{value:.1f} {unit}"
        value /= 1024
    return f"{size} B"  # unreachable: the loop returns


def format_time(ns: int) -> str:
    """'Dec 14 2026 07:31:13.123456789 (1797240673.123456789)', local time, as rosbag2 prints it."""
    seconds, rest = divmod(int(ns), 1_000_000_000)
    return f"{time.strftime('%b %d %Y %H:%M:%S', time.localtime(seconds))}.{rest:09d} ({seconds}.{rest:09d})"


def format_duration(ns: int) -> str:
    """Nanoseconds as rosbag2 prints a duration (``12.000000001s``)."""
    seconds, rest = divmod(int(ns), 1_000_000_000)
    return f"{seconds}.{rest:09d}s"


def _service_type(topic_type: str) -> str:
    return topic_type[:-len("_Event")] if topic_type.endswith("_Event") else topic_type


def service_counts(bag: BagReader, topic: str) -> tuple[int, int]:
    """(requests, responses) among a service-event topic's messages: the event type is the first byte
    after the CDR header (service_msgs/ServiceEventInfo: REQUEST_SENT 0, REQUEST_RECEIVED 1,
    RESPONSE_SENT 2, RESPONSE_RECEIVED 3)."""
    requests = responses = 0
    for m in bag.messages(topics=[topic]):
        kind = m.data[4] if len(m.data) > 4 else 255
        requests += kind in (0, 1)
        responses += kind in (2, 3)
    return requests, responses


def format_info(bag: BagReader, meta: BagMetadata, verbose: bool = False) -> str:
    """What ``ros2 bag info`` prints for the bag."""
    size = sum(f.stat().st_size for f in bag.files)
    topics = [t for t in bag.topics.values() if not t.is_service_event]
    services = [t for t in bag.topics.values() if t.is_service_event]
    lines = [f"Files:             {bag.files[0].name if bag.files else ''}"]
    lines += [f"{INDENT}{f.name}" for f in bag.files[1:]]
    lines += [f"Bag size:          {human_size(size)}",
              f"Storage id:        {meta.storage_identifier or 'mcap'}",
              f"ROS Distro:        {meta.ros_distro or 'unknown'}",
              f"Duration:          {format_duration(meta.duration_ns)}",
              f"Start:             {format_time(meta.starting_time_ns)}",
              f"End:               {format_time(meta.starting_time_ns + meta.duration_ns)}",
              f"Messages:          {sum(t.message_count for t in topics)}"]
    rows = [f"Topic: {t.name} | Type: {t.type or '(no schema)'} | Count: {t.message_count} | "
            f"Serialization Format: {t.serialization_format}" for t in topics]
    lines.append("Topic information: " + (f"\n{INDENT}".join(rows)))
    lines.append(f"Services:          {len(services)}")
    rows = []
    for t in services:
        head = f"Service: {t.name[:-len(SERVICE_EVENT_SUFFIX)]} | Type: {_service_type(t.type)} | "
        if verbose:  # as ros2 bag info -v: requests and responses instead of events
            requests, responses = service_counts(bag, t.name)
            counts = f"Request Count: {requests} | Response Count: {responses}"
        else:
            counts = f"Event Count: {t.message_count}"
        rows.append(f"{head}{counts} | Serialization Format: {t.serialization_format}")
    lines.append("Service information: " + (f"\n{INDENT}".join(rows)))
    if bag.custom_data:
        lines.append("Custom data:       " + ", ".join(f"{k}={v}" for k, v in sorted(bag.custom_data.items())))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``snake-bag info``: the exit code (2 with one line for something that is not a bag)."""
    parser = argparse.ArgumentParser(prog="snake-bag info", description="What a bag holds (`ros2 bag info`).")
    parser.add_argument("bag", type=Path, help="bag directory or .mcap file")
    parser.add_argument("-t", "--topic-name", action="store_true", help="only the topic names, one per line")
    parser.add_argument("-v", "--verbose", action="store_true",
                        help="services' request and response counts (reads their messages)")
    args = parser.parse_args(argv)
    try:
        with BagReader(args.bag) as bag:
            meta = bag.metadata if bag.metadata is not None else bag.indexed_metadata()
            if bag.metadata is None and args.bag.is_dir():
                print(f"snake-bag info: {args.bag} has no metadata.yaml; read from the files "
                      "(`snake-bag reindex` writes one)", file=sys.stderr)
            if args.topic_name:
                text = "\n".join(t.name for t in bag.topics.values() if not t.is_service_event)
            else:
                text = format_info(bag, meta, verbose=args.verbose)
        print(text, flush=True)
    except BagError as exc:
        print(f"snake-bag info: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `snake-bag info BAG | head -1`: the reader has what it wanted
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


if __name__ == "__main__":
    sys.exit(main())
