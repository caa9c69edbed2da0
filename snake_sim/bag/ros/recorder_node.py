"""``recorder``: record topics to a rosbag2-compatible MCAP bag (what ``ros2 bag record -s mcap`` writes).

    recorder -o BAG [TOPIC ...] [-a] [-e REGEX] [-x REGEX] [--exclude-topics T ...] [--chunk-size B]
             [--max-bag-size B] [--max-bag-duration S] [--custom-data KEY=VALUE ...] [--ros-args ...]

The flags are ``ros2 bag record``'s: ``-e/--regex`` records the topics the expression matches,
``-x/--exclude-regex`` leaves out the ones it matches (both match the whole name, as rosbag2's do).

Subscriptions are raw (the received CDR bytes are stored, never re-serialized: see docs/bags.md),
with the QoS adapted to the publishers' offers as rosbag2 does; topics that appear later are picked
up. log_time is the receive time on the node's clock (sim time with use_sim_time). SIGINT/SIGTERM
drain what has arrived, finish the file and write metadata.yaml.
"""

from __future__ import annotations

import argparse
import functools
import re
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import rclpy
import yaml
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription

from snake_sim.bag import msgdefs
from snake_sim.bag.errors import BagError
from snake_sim.bag.ros.ros_qos import qos_to_profile
from snake_sim.bag.writer import DEFAULT_CHUNK_SIZE, STORAGE_PRESETS, BagWriter
from snake_sim.bag.writer_process import BagWriterProcess
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.ros import interface as ros
from snake_sim.ros.launch_gate import wait_for_launcher

POLL_INTERVAL = 0.020  # s between looks at the subscriptions when nothing was waiting (50 Hz)
DRAIN_LIMIT = 30.0  # s: publishers still alive after the signal (a resending simulator) must not hold it forever


def subscription_qos(offers: list[QoSProfile]) -> QoSProfile:
    """Reliable / transient-local only if every publisher offers it (rosbag2's adapt_request_to_offers); deep."""
    reliable = all(q.reliability == ReliabilityPolicy.RELIABLE for q in offers)
    latched = all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in offers)
    return QoSProfile(depth=10000,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


IN_PROCESS = "in process"  # a topic handed over by the nodes of this process (RecorderNode.take_in_process)


class RecorderNode(Node):
    """Subscribes to the selected topics as they appear and writes their CDR bytes. Driven by an
    executor (callbacks and timers: the composed process) or, without one, by :meth:`poll` and
    :meth:`discover` from the recorder's own loop (``polled=True``)."""

    def __init__(self, writer: BagWriter | BagWriterProcess, topics: list[str], record_all: bool, exclude: str | None,
                 polled: bool = False, regex: str | None = None, exclude_topics: list[str] | None = None,
                 use_sim_time: bool = False) -> None:
        super().__init__("recorder", parameter_overrides=[Parameter("use_sim_time", value=True)]
                         if use_sim_time else [])
        self.sim_time = use_sim_time
        self.writer = writer
        self.wanted = [t if t.startswith("/") else "/" + t for t in topics]
        self.record_all = record_all
        self.exclude = re.compile(exclude) if exclude else None
        self.regex = re.compile(regex) if regex else None
        self.exclude_topics = {t if t.startswith("/") else "/" + t for t in exclude_topics or []}
        self.subscriptions_by_topic: dict[str, Subscription | str | None] = {}  # None: not recorded
        self.handed: set[str] = set()  # topics the nodes of this process hand over instead (take_in_process)
        self.received = 0
        self.write_error: OSError | None = None
        self.started = time.monotonic()
        self.warned_missing = False
        self.fast_timer = None
        self.discover()
        if not polled:
            wall = Clock(clock_type=ClockType.STEADY_TIME)  # discovery must go on while sim time stands still
            self.fast_timer = self.create_timer(0.05, self.discover, clock=wall)
            self.create_timer(1.0, self.discover, clock=wall)

    def selected(self, topic: str) -> bool:
        """Whether ``topic`` is to be recorded (the topic list, --all, the regexes)."""
        if topic in self.exclude_topics or (self.exclude and self.exclude.fullmatch(topic)):
            return False
        return self.record_all or topic in self.wanted or bool(self.regex and self.regex.fullmatch(topic))

    def discover(self) -> None:
        """Subscribe to the selected topics the graph shows and this recorder does not have yet."""
        if time.monotonic() - self.started > 3.0 and self.fast_timer is not None:
            self.fast_timer.cancel()
            self.fast_timer = None
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscriptions_by_topic or not self.selected(topic):
                continue
            if len(types) != 1:
                self.get_logger().warn(f"{topic} has several types {types}; not recorded", once=True)
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue  # only subscribers so far: wait for a publisher's QoS offer
            type_name = types[0]
            try:
                msg_class = msgdefs.message_class(type_name)
                type_hash = str(infos[0].topic_type_hash)
                self.writer.add_topic(topic, type_name, [qos_to_profile(i.qos_profile) for i in infos],
                                      type_hash if type_hash.startswith("RIHS") else None)
            except BagError as exc:
                self.get_logger().warn(f"{topic}: {exc}; not recorded", once=True)
                self.subscriptions_by_topic[topic] = None
                continue
            if topic in self.handed:
                self.subscriptions_by_topic[topic] = IN_PROCESS
            else:
                self.subscriptions_by_topic[topic] = self.create_subscription(
                    msg_class, topic, functools.partial(self.on_message, topic),
                    subscription_qos([i.qos_profile for i in infos]), raw=True)
            where = " (handed over in the process)" if topic in self.handed else ""
            self.get_logger().info(f"recording {topic} [{type_name}]{where}")
        missing = [t for t in self.wanted if t not in self.subscriptions_by_topic]
        if missing and not self.warned_missing and time.monotonic() - self.started > 5.0:
            self.warned_missing = True
            self.get_logger().warn(f"not published (yet): {', '.join(missing)}")

    def discovery_interval(self) -> float:
        """How often to look for new topics: often at first, while the nodes come up."""
        return 0.05 if time.monotonic() - self.started < 3.0 else 1.0

    def poll(self) -> int:
        """Take and write every message already received, on every subscription; how many. Log time is
        the middleware's receive time and publish time the publisher's source time, as rosbag2 stores."""
        taken = 0
        for topic, sub in self.subscriptions_by_topic.items():
            if not isinstance(sub, Subscription):  # not recorded, or handed over in the process
                continue
            while self.write_error is None:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                data, info = got
                received = None if self.sim_time else info.get("received_timestamp") or None
                self.on_message(topic, data, received, info.get("source_timestamp") or None)
                taken += 1
        return taken

    def take_in_process(self, topics: list[str]) -> Callable[[str, bytes], None]:
        """Record ``topics`` from the nodes of this process, which hand over each message's bytes as they
        publish it (snake_sim.ros.in_process), instead of through a subscription: the same bytes, with the
        hand-over's wall time as log time, and no copy through Fast DDS. Call before the topics appear."""
        self.handed.update(topics)
        return self.on_handed

    def on_handed(self, topic: str, data: bytes) -> None:
        """A message a node of this process handed over as published."""
        if topic not in self.subscriptions_by_topic:
            if not self.selected(topic):
                return
            self.discover()  # the first message of a topic the graph has only just shown
            if topic not in self.subscriptions_by_topic:
                return
        if self.subscriptions_by_topic[topic] is IN_PROCESS:
            self.on_message(topic, data)

    def on_message(self, topic: str, data: bytes, log_time: int | None = None,
                   publish_time: int | None = None) -> None:
        """Write one message (log time: now, unless given); a write error stops the recording."""
        if self.write_error is not None:
            return
        if log_time is None:  # rclpy's clock builds two objects per call; the wall clock is what it reads
            log_time = self.get_clock().now().nanoseconds if self.sim_time else time.time_ns()
        try:
            self.writer.write(topic, log_time, data, publish_time)
        except OSError as exc:  # a full disk, a removed directory: stop recording, say why, keep the bag
            self.write_error = exc
            return
        self.received += 1


def parse_args(argv: list[str], prog: str = "recorder") -> argparse.Namespace:
    """The recorder's arguments (``ros2 bag record``'s)."""
    parser = argparse.ArgumentParser(prog=prog, formatter_class=DefaultsHelpFormatter,
                                     description="Record ROS 2 topics to a rosbag2 MCAP bag.")
    parser.add_argument("-o", "--output", required=True, help="bag directory to create")
    parser.add_argument("topics", nargs="*", help="topics to record")
    parser.add_argument("--topics", dest="more_topics", nargs="+", default=[], metavar="TOPIC",
                        help="topics to record (as the positional list)")
    parser.add_argument("-s", "--storage", choices=("mcap",), default="mcap", help="storage plugin")
    parser.add_argument("--use-sim-time", action="store_true",
                        help="log times from /clock (the node's sim time) instead of the receive time")
    parser.add_argument("-a", "--all", action="store_true", help="every topic, including ones that appear later")
    parser.add_argument("-e", "--regex", default=None, help="also record every topic this expression matches")
    parser.add_argument("-x", "--exclude-regex", "--exclude", dest="exclude", default=None,
                        help="regular expression of topics not to record")
    parser.add_argument("--exclude-topics", nargs="+", default=[], metavar="TOPIC", help="topics not to record")
    parser.add_argument("--chunk-size", type=int, default=None,
                        help=f"bytes per MCAP chunk (default {DEFAULT_CHUNK_SIZE}, x16 with zstd_small)")
    parser.add_argument("--storage-preset-profile", choices=tuple(STORAGE_PRESETS), default="none",
                        help="rosbag2's MCAP presets: none and zstd_fast write zstd chunks, zstd_small larger ones, "
                        "fastwrite uncompressed ones (docs/bags.md)")
    parser.add_argument("-b", "--max-bag-size", type=int, default=0, help="split after this many bytes (0: never)")
    parser.add_argument("-d", "--max-bag-duration", type=float, default=0.0,
                        help="split after this many s (0: never)")
    parser.add_argument("--custom-data", nargs="*", default=[], metavar="KEY=VALUE",
                        help="stored in metadata.yaml custom_data")
    parser.add_argument("--custom-data-file", type=Path, default=None, metavar="FILE.yaml",
                        help="more custom data, a YAML mapping of strings (for values too long for a command line)")
    args = parser.parse_args(argv)
    args.topics = [*args.topics, *args.more_topics]
    if not args.topics and not args.all and not args.regex:
        parser.error("give topics to record, --regex or --all")
    for flag, value in (("--regex", args.regex), ("--exclude-regex", args.exclude)):
        try:
            re.compile(value or "")
        except re.error as exc:
            parser.error(f"{flag} is not a regular expression: {exc}")
    for item in args.custom_data:
        if "=" not in item:
            parser.error(f"--custom-data expects KEY=VALUE, got {item!r}")
    args.custom = dict(item.split("=", 1) for item in args.custom_data)
    if args.custom_data_file is not None:

        try:
            extra = yaml.safe_load(args.custom_data_file.read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            parser.error(f"--custom-data-file {args.custom_data_file}: {' '.join(str(exc).split())}")
        if not isinstance(extra, dict):
            parser.error(f"--custom-data-file {args.custom_data_file}: expected a mapping")
        args.custom.update({str(k): str(v) for k, v in extra.items()})
    return args


class RecorderStartError(Exception):
    """The bag cannot be created: ``line`` says why, ``code`` is the exit code."""

    def __init__(self, line: str, code: int) -> None:
        super().__init__(line)
        self.line, self.code = line, code


def open_writer(args: argparse.Namespace, process: BagWriterProcess | None = None) -> BagWriter | BagWriterProcess:
    """The bag the arguments ask for, written here or (``process``) by that writer process."""
    try:
        compression, chunks = STORAGE_PRESETS[args.storage_preset_profile]
        chunk_size = args.chunk_size if args.chunk_size is not None else DEFAULT_CHUNK_SIZE * chunks
        bag = {"chunk_size": chunk_size, "max_file_size": args.max_bag_size,
               "max_file_duration_ns": int(args.max_bag_duration * 1e9), "custom_data": args.custom,
               "compression": compression}
        return BagWriter(args.output, **bag) if process is None else process.open(args.output, **bag)
    except BagError as exc:
        raise RecorderStartError(f"recorder: {exc}", 2) from None
    except OSError as exc:  # a full disk or a read-only place before the first message
        raise RecorderStartError(f"recorder: {write_failure(args.output, exc)}", 3) from None


def drain(node: RecorderNode, take: Callable[[], int]) -> None:
    """Take what has already arrived (until 0.3 s without a message): nothing received is lost.
    ``take`` takes some and says how many."""
    quiet_since = drain_start = time.monotonic()
    while (node.write_error is None and time.monotonic() - quiet_since < 0.3
           and time.monotonic() - drain_start < DRAIN_LIMIT):
        if take():
            quiet_since = time.monotonic()


def polled(node: RecorderNode) -> Callable[[], int]:
    """A drain step for a recorder that takes its messages itself (poll)."""
    def take() -> int:
        taken = node.poll()
        if not taken:
            time.sleep(POLL_INTERVAL)
        return taken

    return take


def by_executor(executor, node: RecorderNode) -> Callable[[], int]:
    """A drain step for a recorder whose messages come through ``executor``."""
    def take() -> int:
        before = node.received
        executor.spin_once(timeout_sec=0.05)
        return node.received - before

    return take


def finish(writer: BagWriter | BagWriterProcess, node: RecorderNode) -> int:
    """Close the bag and say how it went in one line; the exit code (3: it could not be written)."""
    count = sum(t.message_count for t in writer.info.topics.values())
    error = node.write_error
    if error is None:
        try:
            writer.close()
        except OSError as exc:
            error = exc
    if error is not None:
        print(f"recorder: {write_failure(writer.dir, error)}; {count} messages were written before it; "
              f"`recover {writer.dir}` rebuilds the bag once there is room", file=sys.stderr)
        return 3
    print(f"recorder: wrote {count} messages on {len(writer.info.topics)} topics to {writer.dir}", file=sys.stderr)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``recorder`` / ``snake-bag record``: the exit code (3: the bag could not be written)."""
    argv = list(sys.argv if argv is None else argv)
    own = rclpy.utilities.remove_ros_args(argv)
    args = parse_args(own[1:], prog=own[0] if own and own[0].startswith("snake-bag") else "recorder")
    ros.ensure_localhost_discovery()
    wait_for_launcher()  # started by swim: nothing is created before the swim starts
    try:
        writer = open_writer(args)
    except RecorderStartError as exc:
        print(exc.line, file=sys.stderr)
        return exc.code
    stop = ros.stop_on_signals(exit_after=DRAIN_LIMIT + 60.0)  # draining, then writing the summary
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = RecorderNode(writer, args.topics, args.all, args.exclude, polled=True, regex=args.regex,
                        exclude_topics=args.exclude_topics, use_sim_time=args.use_sim_time)
    # No executor: a wake-up per message costs more CPU than the message itself at 1 kHz (on either
    # executor); taking whatever has arrived every POLL_INTERVAL costs a fraction of that
    # (benchmarks/bench_realtime.py), and the middleware's queue holds what arrives in between.
    take = polled(node)
    try:
        next_discovery = time.monotonic() + node.discovery_interval()
        while stop["signal"] is None and rclpy.ok() and node.write_error is None:
            if time.monotonic() >= next_discovery:
                node.discover()
                next_discovery = time.monotonic() + node.discovery_interval()
            take()
        drain(node, take)
    finally:
        code = finish(writer, node)
        node.destroy_node()
        rclpy.try_shutdown()
    return code


def write_failure(bag_dir, error: OSError) -> str:
    """One line: what could not be written, why, and how much room is left there."""
    place = Path(bag_dir).absolute()
    while not place.exists() and place != place.parent:  # a bag that could not even be created
        place = place.parent
    try:
        free = f"{shutil.disk_usage(place).free} bytes free there"
    except OSError:
        free = "free space unknown"
    return f"cannot write {bag_dir}: {error.strerror or error} ({free})"


if __name__ == "__main__":
    sys.exit(main())
