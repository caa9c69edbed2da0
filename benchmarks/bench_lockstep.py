"""Lockstep control steps per second, n = 10, simulator + controller + energy monitor as processes.

Starts the three nodes exactly as `swim` does (paused), releases them, measures for --seconds of
wall time, and prints the step rate and where the time goes: per-process CPU time per step (from
/proc), the simulator's own physics time per step (its diagnostics), and the in-process cost of
(de)serializing the messages one step moves. What is left of the wall time per step is the
cross-process round trip (executor wake-ups, DDS transport). Targets: >= 1000 steps/s, aim 2000.

    .venv/bin/python benchmarks/bench_lockstep.py [--seconds 10] [--executor events|single]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT))

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from ros_helpers import fresh_domain, listener, nodes, spin_until, unpause  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process and its threads."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def serialization_cost(n: int = 10, repeats: int = 20000) -> tuple[float, float]:
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState

    msg = JointState(name=[f"joint_{i}" for i in range(1, n)], position=[0.1] * (n - 1),
                     velocity=[0.2] * (n - 1), effort=[0.3] * (n - 1))
    t0 = time.perf_counter()
    for _ in range(repeats):
        raw = serialize_message(msg)
    t1 = time.perf_counter()
    for _ in range(repeats):
        deserialize_message(raw, JointState)
    t2 = time.perf_counter()
    return (t1 - t0) / repeats, (t2 - t1) / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--executor", choices=("events", "single"), default="events")
    args = parser.parse_args()
    os.environ["SNAKE_EXECUTOR"] = args.executor
    domain = fresh_domain()
    status: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == "underwater_snake/simulator":
                status.update({kv.key: kv.value for kv in st.values})

    with listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
        with nodes(domain, {"simulator": ["start_paused:=true"], "controller": [], "energy_monitor": []}) as procs:
            unpause(node, ex)
            spin_until(ex, lambda: int(status.get("steps", 0)) > 500, timeout=60)  # warm-up (numba cache load)
            steps0, phys0 = int(status["steps"]), float(status["physics_seconds"])
            cpu0 = [cpu_seconds(p.pid) for p in procs]
            t0 = time.monotonic()
            spin_until(ex, lambda: False, timeout=args.seconds)
            wall = time.monotonic() - t0
            cpu1 = [cpu_seconds(p.pid) for p in procs]
            steps1, phys1 = int(status["steps"]), float(status["physics_seconds"])
    steps = steps1 - steps0  # diagnostics come once a second: a window of whole seconds
    rate = steps / wall
    ser, de = serialization_cost()
    per_step_us = 1e6 / rate
    print(f"lockstep, n = 10, 1 ms control period, executor {args.executor}: {rate:.0f} steps/s "
          f"(real-time factor {rate / 1000:.2f}; target >= 1000, aim 2000)")
    print(f"wall time per step: {per_step_us:.0f} us, of which")
    print(f"  simulator physics (compiled period):      {1e6 * (phys1 - phys0) / steps:6.0f} us")
    for name, a, b in zip(("simulator", "controller", "energy_monitor"), cpu0, cpu1, strict=True):
        print(f"  {name + ' CPU':28s}           {1e6 * (b - a) / steps:6.0f} us")
    print(f"  JointState (de)serialization: {1e6 * ser:.1f} / {1e6 * de:.1f} us each; "
          f"~4 published and ~6 received per step = {1e6 * (4 * ser + 6 * de):.0f} us")
    print("  the rest of each step is the round trip simulator -> controller -> simulator across processes "
          "(executor wake-up and DDS transport); 2 cores serve 3 node processes")


if __name__ == "__main__":
    main()
