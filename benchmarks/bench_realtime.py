"""Realtime at 1 ms with the recorder on: lateness, dropped periods, CPU per process, lost messages.

Runs `swim --mode realtime --duration S` (default 60 s of simulated time, recording every topic), the
default separate processes, and prints the simulator's timing figures (from its diagnostics), each
process's CPU per control period (sampled from /proc while it runs; the launcher, which follows the
run, is one of them) and what the bag lost: every /joint_states and /joint_command stamp from 0 to
the end must be there.

    .venv/bin/python benchmarks/bench_realtime.py [--duration 60] [--json] [swim options ...]
    .venv/bin/python benchmarks/bench_realtime.py --topic-based [--duration 60]

``--topic-based`` runs the simulator as ros2_control's hardware instead (hardware_interface topic_based,
pinned alone on the last CPU), driven by the stand-in for the controller manager publishing position
commands at 1 kHz (snake_control/ros/topic_based_stand_in.py), and prints the same timing and what the
recording of both robot topics lost.

It also prints the share of each CPU the host stole from this VM over the same window (/proc/stat):
a run with a few per cent stolen is a slow minute of the machine, not of the code.

Targets: 0 dropped periods, p99 lateness <= 1 ms, recorder <= 100 us CPU per period, nothing lost.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT))

from bench_lockstep import cpu_seconds, steal_seconds  # noqa: E402
from support.ros import env_for, fresh_domain  # noqa: E402

from snake_sim.bag.reader import BagReader  # noqa: E402

SETTLE = 5.0  # s after the last process appears before CPU is counted
NAMES = {"simulator_node": "simulator", "controller_node": "controller", "monitor_node": "energy_monitor",
         "recorder_node": "recorder"}


def children(pid: int) -> dict[int, str]:
    """The swim's node processes: pid -> node name."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid:
            name = next((v for k, v in NAMES.items() if k in cmdline), None)
            if name:
                found[int(entry.name)] = name
    return found


def stepping_until(simulator: list[tuple[float, float]]) -> float:
    """The time of the last sample while the simulator was still stepping: a stopped one idles, at a
    fraction of the CPU per second it takes while running."""
    rates = [(t1, (c1 - c0) / (t1 - t0)) for (t0, c0), (t1, c1) in zip(simulator, simulator[1:], strict=False)]
    busiest = max((rate for _, rate in rates), default=0.0)
    return max((t for t, rate in rates if rate >= 0.25 * busiest), default=simulator[-1][0])


def lost_stamps(bag: Path, topic: str, dt_ns: int) -> tuple[int, int]:
    """(messages, stamps missing between the first and the last) of a per-period topic."""
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    stamps = set()
    with BagReader(bag) as reader:
        for m in reader.messages(topics=[topic]):
            stamp = deserialize_message(m.data, JointState).header.stamp
            stamps.add(stamp.sec * 1_000_000_000 + stamp.nanosec)
    if not stamps:
        return 0, 0
    expected = (max(stamps) - min(stamps)) // dt_ns + 1
    return len(stamps), int(expected - len(stamps))


def topic_based(duration: float, as_json: bool) -> None:
    """The simulator as ros2_control's hardware (hardware_interface topic_based, realtime, pinned alone on
    the last CPU as swim pins it), driven by the stand-in for the controller manager publishing position
    commands at 1 kHz, with the recorder on both robot topics and /diagnostics."""
    import os
    import signal

    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message
    from std_srvs.srv import SetBool

    from snake_sim import topics

    domain = fresh_domain()
    env = env_for(domain)
    cpus = sorted(os.sched_getaffinity(0))
    simulator_cpu, others = ({cpus[-1]}, set(cpus[:-1])) if len(cpus) >= 2 else (set(cpus), set(cpus))
    params = str(ROOT / "config" / "swim.yaml")
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"

        def start(cmd: list[str], where: set[int]) -> subprocess.Popen:
            return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                    preexec_fn=lambda: os.sched_setaffinity(0, where))

        procs = [start([sys.executable, "-m", "snake_sim.ros.simulator_node", "--ros-args", "--params-file", params,
                        "-p", "simulator:hardware_interface:=topic_based", "-p", "simulator:mode:=realtime",
                        "-p", "simulator:start_paused:=true"], simulator_cpu),
                 start([sys.executable, "-m", "snake_control.ros.topic_based_stand_in", "--rate", "1000"], others),
                 start([sys.executable, "-m", "snake_sim.bag.ros.recorder_node", "-o", str(bag), "/robot_joint_states",
                        "/robot_joint_commands", topics.DIAGNOSTICS], others)]
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        node = rclpy.create_node("bench_topic_based", context=context)
        try:
            pause = node.create_client(SetBool, topics.SIMULATOR_PAUSE)
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and not (
                    pause.service_is_ready()
                    and {"recorder", "topic_based_ros2_control_stand_in"} <= {
                        i.node_name for i in node.get_subscriptions_info_by_topic("/robot_joint_states")}):
                time.sleep(0.2)
            time.sleep(2.0)  # the recorder's and the simulator's sides of discovery
            steal0 = (time.monotonic(), steal_seconds())
            released = time.time_ns()  # the recorder's log times are wall time
            future = pause.call_async(SetBool.Request(data=False))
            executor = rclpy.executors.SingleThreadedExecutor(context=context)
            executor.add_node(node)
            executor.spin_until_future_complete(future, timeout_sec=10)
            time.sleep(duration)
            steal1 = (time.monotonic(), steal_seconds())
        finally:
            for p in procs:
                p.send_signal(signal.SIGINT)
            for p in procs:
                p.wait(timeout=60)
            node.destroy_node()
            rclpy.shutdown(context=context)
        states, states_missing = lost_stamps(bag, "/robot_joint_states", 1_000_000)
        with BagReader(bag) as reader:
            commands = sum(1 for _ in reader.messages(topics=["/robot_joint_commands"], start=released))
            status = {}
            for m in reader.messages(topics=[topics.DIAGNOSTICS]):
                for st in deserialize_message(m.data, DiagnosticArray).status:
                    if st.name == topics.SIMULATOR_STATUS:
                        status = {kv.key: kv.value for kv in st.values}
    steal = [(b - a) / (steal1[0] - steal0[0]) for a, b in zip(steal0[1], steal1[1], strict=True)]
    steps = int(status.get("steps", 0))
    result = {"periods": steps, "dropped_periods": int(status.get("dropped_periods", -1)),
              "lateness_p50_s": float(status.get("lateness_p50_s", "nan")),
              "lateness_p99_s": float(status.get("lateness_p99_s", "nan")),
              "states_recorded": states, "states_missing": states_missing, "commands_recorded": commands,
              "stale_commands": int(status.get("stale_commands", 0)), "steal_fraction": steal}
    print(f"topic-based hardware interface, realtime 1 ms, stand-in at 1 kHz: {steps} periods in {duration:g} s")
    print(f"  dropped periods {result['dropped_periods']}, lateness p50 {1e3 * result['lateness_p50_s']:.3f} ms, "
          f"p99 {1e3 * result['lateness_p99_s']:.3f} ms (target <= 1 ms)")
    print(f"  /robot_joint_states {states} recorded, {states_missing} missing; /robot_joint_commands {commands} "
          f"recorded after the release ({commands / max(steps, 1):.3f} per period)")
    print("  stolen by the host (steal time, per CPU): " + ", ".join(f"cpu{i} {100 * f:.1f} %"
                                                                        for i, f in enumerate(steal)))
    if as_json:
        print(json.dumps(result))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0, help="simulated seconds")
    parser.add_argument("--json", action="store_true", help="one JSON object on the last line")
    parser.add_argument("--topic-based", action="store_true",
                        help="the simulator as ros2_control hardware, driven by the stand-in at 1 kHz (docs/hil.md)")
    args, swim_args = parser.parse_known_args()
    if args.topic_based:
        topic_based(args.duration, args.json)
        return
    domain = fresh_domain()
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        cmd = [sys.executable, "-m", "snake_energy.launch", "--mode", "realtime", "--duration", str(args.duration),
               "--distance", "1000", "--bag", str(bag), "--json", "--domain-id", str(domain), *swim_args]
        swim = subprocess.Popen(cmd, env=env_for(domain), stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        samples: dict[int, list[tuple[float, float]]] = {}  # pid -> (time, cpu) once a second
        names: dict[int, str] = {}
        steal: list[tuple[float, list[float]]] = []  # (time, per-CPU steal) once a second
        while swim.poll() is None:
            steal.append((time.monotonic(), steal_seconds()))
            for pid, name in {swim.pid: "launcher", **children(swim.pid)}.items():
                try:
                    sample = (time.monotonic(), cpu_seconds(pid))
                except OSError:
                    continue
                names[pid] = name
                samples.setdefault(pid, []).append(sample)
            time.sleep(1.0)
        out = swim.stdout.read()
        if swim.returncode != 0:
            sys.exit(f"bench_realtime: swim exited with {swim.returncode}")
        summary = json.loads(out.strip().splitlines()[-1])
        dt_ns = 1_000_000
        lost = {t: lost_stamps(bag, t, dt_ns) for t in ("/joint_states", "/joint_command")}
    timing = summary["timing"]
    periods = summary["sim_time"] / 1e-3
    # One window for every process: from SETTLE after the last of them appeared (imports, discovery
    # and the paused start are over) to the simulator's stop (after it the launcher analyses the bag,
    # which is no per-period cost), with the periods stepped in it taken from the run's real-time factor.
    start = max(runs[0][0] for runs in samples.values()) + SETTLE
    end = stepping_until(samples[next(pid for pid, name in names.items() if name == "simulator")])
    cpu = {}
    for pid, runs in samples.items():
        window = [sample for sample in runs if start <= sample[0] <= end]
        if len(window) >= 2:
            (t0, c0), (t1, c1) = window[0], window[-1]
            cpu[names[pid]] = 1e6 * (c1 - c0) / max((t1 - t0) / summary["wall_time"] * periods, 1)
    stolen = [sample for sample in steal if start <= sample[0] <= end]
    steal_fraction = ([(b - a) / (stolen[-1][0] - stolen[0][0]) for a, b in zip(stolen[0][1], stolen[-1][1],
                                                                                 strict=True)]
                      if len(stolen) >= 2 else [])
    result = {"duration_s": summary["sim_time"], "wall_time_s": summary["wall_time"],
              "periods": int(periods), **timing, "cpu_us_per_period": cpu, "steal_fraction": steal_fraction,
              "lost": {t: missing for t, (_, missing) in lost.items()},
              "recorded": {t: count for t, (count, _) in lost.items()}}
    print(f"realtime, 1 ms, recording: {summary['sim_time']:.1f} s simulated in {summary['wall_time']:.1f} s wall")
    print(f"  dropped periods {timing['dropped_periods']} of {int(periods)} (target 0), late ticks "
          f"{timing['late_ticks']}, lateness p50 {1e3 * timing['lateness_p50_s']:.3f} ms, p99 "
          f"{1e3 * timing['lateness_p99_s']:.3f} ms (target <= 1 ms), max {1e3 * timing['max_lateness_s']:.1f} ms")
    print("  CPU per period: " + ", ".join(f"{n} {us:.0f} us" for n, us in sorted(cpu.items()))
          + " (recorder target <= 100 us)")
    print("  stolen by the host (steal time, per CPU): " + ", ".join(f"cpu{i} {100 * f:.1f} %"
                                                                        for i, f in enumerate(steal_fraction)))
    print("  bag: " + ", ".join(f"{t} {count} recorded, {missing} missing" for t, (count, missing) in lost.items()))
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
