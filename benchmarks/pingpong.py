"""The transport ceiling for lockstep: a bare two-process rclpy JointState ping-pong.

    python benchmarks/pingpong.py pong [--raw]              # answers every /bench/ping on /bench/pong
    python benchmarks/pingpong.py ping [--raw] --seconds S [--subscribers K]  # round trips per second (JSON)

Both sides use what the nodes use: the stream QoS, ros_interface.make_executor(), n = 10 JointState
messages. No physics, no control law: what is left is rclpy's executor and Fast DDS, which is what a
lockstep step (state out, command back) cannot go below. Plain, each side takes and publishes
message objects, as an rclpy node does by default; ``--raw``, CDR bytes (raw subscriptions, bytes
published, snake_sim.ros.cdr), as the simulator and the controller do. ``--subscribers 2``: ping starts
once a second subscriber (a recorder of both topics) listens to /bench/ping and /bench/pong.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import rclpy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

from snake_sim.ros import cdr  # noqa: E402
from snake_sim.ros import interface as ros  # noqa: E402

JOINTS = 9
ENCODER = cdr.JointStateEncoder(ros.joint_names(JOINTS + 1), JOINTS, JOINTS, JOINTS)
DECODER = cdr.JointStateDecoder(ros.joint_names(JOINTS + 1))


def message() -> JointState:
    return JointState(name=ros.joint_names(JOINTS + 1), position=[0.1] * JOINTS, velocity=[0.2] * JOINTS,
                      effort=[0.3] * JOINTS)


def raw_message(stamp_ns: int) -> bytes:
    return ENCODER.encode(stamp_ns, [0.1] * JOINTS, [0.2] * JOINTS, [0.3] * JOINTS)


def pong(stop: dict, raw: bool) -> None:
    node = rclpy.create_node("bench_pong")
    pub = node.create_publisher(JointState, "/bench/pong", ros.QOS_STREAM)

    def answer(msg: JointState) -> None:
        out = message()
        out.header.stamp = msg.header.stamp
        pub.publish(out)

    def answer_raw(data: bytes) -> None:
        pub.publish(raw_message(DECODER(data).stamp_ns))

    node.create_subscription(JointState, "/bench/ping", answer_raw if raw else answer, ros.QOS_STREAM, raw=raw)
    executor = ros.make_executor()
    executor.add_node(node)
    while stop["signal"] is None:
        executor.spin_once(timeout_sec=0.1)


def ping(seconds: float, stop: dict, raw: bool, subscribers: int = 1) -> dict:
    node = rclpy.create_node("bench_ping")
    pub = node.create_publisher(JointState, "/bench/ping", ros.QOS_STREAM)
    count = {"n": 0}

    def send() -> None:
        if raw:
            pub.publish(raw_message(count["n"]))
            return
        msg = message()
        msg.header.stamp = ros.to_stamp(count["n"])
        pub.publish(msg)

    def on_pong(msg) -> None:
        if raw:
            DECODER(msg)
        count["n"] += 1
        send()

    sub = node.create_subscription(JointState, "/bench/pong", on_pong, ros.QOS_STREAM, raw=raw)
    executor = ros.make_executor()
    executor.add_node(node)
    deadline = time.monotonic() + 60
    while ((pub.get_subscription_count() < subscribers or sub.get_publisher_count() == 0
            or node.count_subscribers("/bench/pong") < subscribers) and time.monotonic() < deadline):
        executor.spin_once(timeout_sec=0.05)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:  # matching settles on the other side too
        executor.spin_once(timeout_sec=0.05)
    send()
    warm = time.monotonic() + 1.0
    while time.monotonic() < warm and stop["signal"] is None:
        executor.spin_once(timeout_sec=0.1)
    n0, t0 = count["n"], time.monotonic()
    while time.monotonic() - t0 < seconds and stop["signal"] is None:
        executor.spin_once(timeout_sec=0.1)
    return {"round_trips_per_s": (count["n"] - n0) / (time.monotonic() - t0)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("ping", "pong"))
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--raw", action="store_true", help="CDR bytes instead of message objects")
    parser.add_argument("--subscribers", type=int, default=1, help="ping: wait for this many on /bench/ping")
    args = parser.parse_args()
    ros.ensure_localhost_discovery()
    stop = ros.stop_on_signals(exit_after=5.0)
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        if args.role == "pong":
            pong(stop, args.raw)
        else:
            print(json.dumps(ping(args.seconds, stop, args.raw, args.subscribers)))
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
