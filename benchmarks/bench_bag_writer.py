"""The bag writer's CPU per message for each storage preset, on a swim's 1 kHz traffic.

Writes the two 1 kHz streams of a swim (/joint_states and /joint_command, JointState bytes of the
n = 10 robot with slowly changing values, as compressible as the real ones) for ``--periods``
periods with each preset, rounds alternating between the presets so that the machine's drift hits
them alike; prints the median microseconds per message, the ratio to ``none`` (rosbag2's default
zstd chunks), the share of a 1 ms period that the recorder's writing takes, and the bytes on disk
per message.

    .venv/bin/python benchmarks/bench_bag_writer.py [--periods 20000] [--rounds 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from snake_sim import topics  # noqa: E402
from snake_sim.bag.qos import QosProfile  # noqa: E402
from snake_sim.bag.writer import DEFAULT_CHUNK_SIZE, STORAGE_PRESETS, BagWriter  # noqa: E402
from snake_sim.robot.robot_description import joint_names  # noqa: E402
from snake_sim.ros.cdr import JointStateEncoder  # noqa: E402

JOINT_STATE = "sensor_msgs/msg/JointState"


def traffic(periods: int) -> list[tuple[str, int, bytes]]:
    names = joint_names(10)
    encoder = JointStateEncoder(names, 9, 9, 9)
    out = []
    for k in range(periods):
        t = k * 1e-3
        phi = 0.3 * np.sin(1.2 * t + 0.35 * np.arange(9))
        stamp = k * 1_000_000
        out.append((topics.JOINT_STATES, stamp, bytes(encoder.encode(stamp, phi, 1.2 * phi, 20 * phi))))
        out.append((topics.JOINT_COMMAND, stamp + 1000, bytes(encoder.encode(stamp, phi, 1.2 * phi, 21 * phi))))
    return out


def write(preset: str, messages: list[tuple[str, int, bytes]]) -> tuple[float, int]:
    """Seconds of CPU per message and bytes on disk."""
    compression, chunks = STORAGE_PRESETS[preset]
    with tempfile.TemporaryDirectory() as scratch:
        bag = Path(scratch) / "bag"
        writer = BagWriter(bag, chunk_size=DEFAULT_CHUNK_SIZE * chunks, compression=compression)
        for topic in (topics.JOINT_STATES, topics.JOINT_COMMAND):
            writer.add_topic(topic, JOINT_STATE, [QosProfile()])
        start = time.process_time()
        for topic, stamp, data in messages:
            writer.write(topic, stamp, data)
        writer.close()
        seconds = time.process_time() - start
        size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
    return seconds / len(messages), size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=int, default=20_000)
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    messages = traffic(args.periods)
    times: dict[str, list[float]] = {p: [] for p in STORAGE_PRESETS}
    sizes: dict[str, int] = {}
    for _ in range(args.rounds):
        for preset in STORAGE_PRESETS:
            per_message, sizes[preset] = write(preset, messages)
            times[preset].append(per_message)
    base = statistics.median(times["none"])
    print(f"{len(messages)} messages ({args.periods} periods at 1 kHz), median of {args.rounds} rounds")
    print(f"{'preset':12s} {'us/message':>10s} {'vs none':>8s} {'of 1 ms':>8s} {'B/message':>10s}")
    for preset, values in times.items():
        median = statistics.median(values)
        print(f"{preset:12s} {median * 1e6:10.2f} {median / base:8.2f} {2 * median / 1e-3:8.1%} "
              f"{sizes[preset] / len(messages):10.1f}")


if __name__ == "__main__":
    main()
