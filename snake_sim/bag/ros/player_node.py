"""``player``: republish a bag's messages with their recorded types and QoS, paced by log time.

    player BAG [--rate R] [--loop] [--topics T ...] [--start-offset S] [--playback-duration S]
               [--clock [HZ]] [--remap FROM:=TO ...] [--wait-for-subscriber TOPIC ...] [--start-paused]
               [--skip-damaged] [--ros-args ...]

As ``ros2 bag play``: --start-offset and --playback-duration count in bag time from the bag's first
message (any topic); --clock publishes /clock from the log times, so that nodes with use_sim_time run
on bag time, and leaves the recorded /clock out (two clocks would jump back and forth).
The recorded CDR bytes are published unchanged. Topics whose type is not installed here are skipped
with one warning each; the rest play. Every chunk's CRC is checked: a damaged chunk stops
the player with one line naming it (exit 2), or with --skip-damaged is logged and skipped.
rosbag2's control services are served under its node name: /rosbag2_player/pause, resume,
toggle_paused, is_paused, get_rate, set_rate, play_next (rosbag2_interfaces).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock

from snake_sim.bag import msgdefs
from snake_sim.bag.errors import BagError
from snake_sim.bag.playback import PlaybackClock
from snake_sim.bag.qos import QosProfile
from snake_sim.bag.reader import BagReader, DamagedChunk
from snake_sim.bag.ros.ros_qos import profile_to_qos
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.ros import interface as ros
from snake_sim.topics import CLOCK

DRAIN_SECONDS = 1.0  # after the last message: reliable delivery needs the process alive
WRITER_DEPTH = 2000


def parse_args(argv: list[str], prog: str = "player") -> argparse.Namespace:
    """The player's arguments (``ros2 bag play``'s)."""
    parser = argparse.ArgumentParser(prog=prog, formatter_class=DefaultsHelpFormatter,
                                     description="Play a rosbag2 MCAP bag back onto ROS 2 topics.")
    parser.add_argument("bag", help="bag directory (or .mcap file)")
    parser.add_argument("-r", "--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    parser.add_argument("-l", "--loop", action="store_true", help="play the bag again and again")
    parser.add_argument("--topics", nargs="+", default=None, help="only these topics")
    parser.add_argument("--start-offset", "--start", dest="start", type=float, default=0.0, metavar="S",
                        help="start S seconds after the bag's first message")
    parser.add_argument("--playback-duration", type=float, default=None, metavar="S",
                        help="play S seconds of bag time from the start (default: to the end)")
    parser.add_argument("-m", "--remap", nargs="+", default=[], metavar="FROM:=TO",
                        help="publish topic FROM under the name TO")
    parser.add_argument("--clock", type=float, nargs="?", const=100.0, default=None, metavar="HZ",
                        help="publish /clock from the log times (default 100 Hz)")
    parser.add_argument("--wait-for-subscriber", nargs="+", default=[], metavar="TOPIC",
                        help="before playing, wait until these topics have a subscriber")
    parser.add_argument("--start-paused", action="store_true",
                        help="start paused: /rosbag2_player/resume (or toggle_paused, play_next) plays")
    parser.add_argument("--skip-damaged", action="store_true",
                        help="log and skip chunks that fail their CRC instead of stopping")
    args = parser.parse_args(argv)
    if not args.rate > 0:
        parser.error("--rate must be > 0")

    if not (math.isfinite(args.rate) and args.rate >= 1e-6):
        parser.error(f"--rate must be a finite number >= 1e-6, got {args.rate}")
    if not (math.isfinite(args.start) and args.start >= 0):
        parser.error(f"--start-offset must be a finite number >= 0, got {args.start}")
    if args.clock is not None and not (math.isfinite(args.clock) and args.clock > 0):
        parser.error(f"--clock must be > 0 Hz, got {args.clock}")
    if args.playback_duration is not None and not (math.isfinite(args.playback_duration)
                                                    and args.playback_duration > 0):
        parser.error(f"--playback-duration must be > 0 s, got {args.playback_duration}")
    remaps = {}
    for pair in args.remap:
        old, sep, new = pair.partition(":=")
        if not (sep and old.startswith("/") and new.startswith("/")):
            parser.error(f"--remap {pair!r}: expected /from:=/to")
        remaps[old] = new
    args.remap = remaps
    return args


class PlayerNode(Node):
    """The publishers and rosbag2's player control services (``/rosbag2_player/pause``, ``resume``,
    ``toggle_paused``, ``is_paused``, ``get_rate``, ``set_rate``, ``play_next``), on a
    :class:`~snake_sim.bag.playback.PlaybackClock`."""

    def __init__(self, topics, remap: dict[str, str] | None = None, clock: PlaybackClock | None = None) -> None:
        super().__init__("rosbag2_player")  # rosbag2's name, so its service names are the same
        self.clock = clock if clock is not None else PlaybackClock()
        self.play_next_requested = False
        self._serve_controls()
        self.publishers_by_topic = {}
        for topic in topics.values():
            qos = profile_to_qos(topic.offered_qos_profiles[0] if topic.offered_qos_profiles else QosProfile())
            # A reliable keep-last writer overwrites what a lagging reader has not received: keep 1 s or more.
            qos.depth = max(qos.depth, WRITER_DEPTH)
            name = (remap or {}).get(topic.name, topic.name)
            self.publishers_by_topic[topic.name] = self.create_publisher(msgdefs.message_class(topic.type),
                                                                         name, qos)
        self.pub_clock = self.create_publisher(Clock, CLOCK, ros.QOS_CLOCK)


    def _serve_controls(self) -> None:
        from rosbag2_interfaces.srv import GetRate, IsPaused, Pause, PlayNext, Resume, SetRate, TogglePaused

        def answer(action: Callable[[], None]):
            def callback(_request, response):
                action()
                return response
            return callback

        clock = self.clock
        self.create_service(Pause, "~/pause", answer(clock.pause))
        self.create_service(Resume, "~/resume", answer(clock.resume))
        self.create_service(TogglePaused, "~/toggle_paused", answer(clock.toggle))

        def is_paused(_request, response):
            response.paused = clock.paused
            return response

        def get_rate(_request, response):
            response.rate = clock.rate
            return response

        def set_rate(request, response):
            response.success = clock.set_rate(request.rate)
            return response

        def play_next(_request, response):
            response.success = clock.paused  # rosbag2: only while paused
            self.play_next_requested = response.success
            return response

        self.create_service(IsPaused, "~/is_paused", is_paused)
        self.create_service(GetRate, "~/get_rate", get_rate)
        self.create_service(SetRate, "~/set_rate", set_rate)
        self.create_service(PlayNext, "~/play_next", play_next)


SERVE_EVERY = 0.05  # s: the control services are answered at least this often, even in a burst


def play(node: PlayerNode, bag: BagReader, args: argparse.Namespace, stop: dict,
         on_damaged: Callable[[DamagedChunk], None] | None = None, executor=None) -> int:
    """Publish the selected messages paced by the node's PlaybackClock; how many. ``executor`` serves
    the control services while waiting (None: no services, plain sleeps)."""
    played = 0
    first = bag.start_time
    if first is None:  # files without statistics: the first message of any topic
        first = next((m.log_time for m in bag.messages(on_damaged=on_damaged)), 0)
    t0_log = first + round(args.start * 1e9)
    end = None if args.playback_duration is None else t0_log + round(args.playback_duration * 1e9)
    clock = node.clock
    served = time.monotonic()

    def wait(seconds: float) -> None:
        nonlocal served
        if executor is None:
            time.sleep(min(seconds, SERVE_EVERY))
        else:
            executor.spin_once(timeout_sec=min(seconds, SERVE_EVERY))
        served = time.monotonic()

    while True:
        messages = bag.messages(topics=node.publishers_by_topic, start=t0_log, stop=end, on_damaged=on_damaged)
        last_clock = None
        clock_step = None if args.clock is None else int(1e9 / args.clock)
        for m in messages:
            offset = m.log_time - t0_log
            while True:
                if stop["signal"] is not None:
                    return played
                if node.play_next_requested:
                    node.play_next_requested = False
                    clock.step_to(offset)
                    break
                left = clock.seconds_until(offset)
                if left <= 0:
                    break
                wait(left)
            if executor is not None and time.monotonic() - served > SERVE_EVERY:
                wait(0.0)
            if clock_step is not None and (last_clock is None or m.log_time - last_clock >= clock_step):
                node.pub_clock.publish(Clock(clock=ros.to_stamp(m.log_time)))
                last_clock = m.log_time
            node.publishers_by_topic[m.topic].publish(m.data)
            played += 1
        time.sleep(DRAIN_SECONDS)
        if not args.loop:
            return played
        node.clock = clock = PlaybackClock(clock.rate, clock.paused)  # the next loop starts at bag time 0


def playable_topics(bag: BagReader, wanted: list[str] | None) -> dict:
    """The bag's topics (those in ``wanted`` if given) whose type is installed here; one warning for
    each one that is not (as rosbag2's player: "Ignoring a topic ..."), and for each wanted topic
    that is not in the bag."""
    topics = {}
    for name, topic in bag.topics.items():
        if wanted and name not in wanted:
            continue
        try:
            msgdefs.message_class(topic.type)
        except BagError as exc:
            print(f"player: ignoring {name}: {exc}", file=sys.stderr)
            continue
        topics[name] = topic
    for name in wanted or []:
        if name not in bag.topics:
            print(f"player: {name} is not in the bag", file=sys.stderr)
    return topics


def main(argv: list[str] | None = None) -> int:
    """``player`` / ``snake-bag play``: the exit code."""
    own, ros_args = ros.split_ros_args(sys.argv if argv is None else argv)
    args = parse_args(own[1:], prog=own[0] if own and own[0].startswith("snake-bag") else "player")
    ros.ensure_localhost_discovery()
    try:
        bag = BagReader(args.bag).open()
    except BagError as exc:
        print(f"player: {exc}", file=sys.stderr)
        return 2
    topics = playable_topics(bag, args.topics)
    if args.clock is not None and CLOCK in topics and CLOCK not in args.remap:
        del topics[CLOCK]  # --clock publishes the bag's time itself
    if not topics:
        print(f"player: nothing to play in {args.bag}", file=sys.stderr)
        return 2
    stop = ros.stop_on_signals()
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    node = PlayerNode(topics, args.remap, PlaybackClock(args.rate, paused=args.start_paused))
    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        for topic in args.wait_for_subscriber:
            pub = node.publishers_by_topic.get(topic)
            if pub is None:
                print(f"player: --wait-for-subscriber {topic}: not in the bag", file=sys.stderr)
                return 2
            while pub.get_subscription_count() == 0 and time.monotonic() < deadline and stop["signal"] is None:
                time.sleep(0.05)
        if args.wait_for_subscriber:
            time.sleep(0.5)  # let matching settle on the subscriber's side too
        skipped: list[DamagedChunk] = []

        def skip(damage: DamagedChunk) -> None:
            skipped.append(damage)
            print(f"player: skipped {damage.describe()}", file=sys.stderr)

        played = play(node, bag, args, stop, skip if args.skip_damaged else None, executor)
        gaps = f", skipped {len(skipped)} damaged chunk(s)" if skipped else ""
        print(f"player: published {played} messages from {args.bag}{gaps}", file=sys.stderr)
    except BagError as exc:
        print(f"player: {exc}", file=sys.stderr)
        return 2
    finally:
        bag.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
