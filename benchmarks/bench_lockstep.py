"""Lockstep control steps per second, n = 10, simulator + controller + energy monitor as processes.

Starts the three nodes exactly as `swim` does (paused), releases them, measures for --seconds of
wall time, and prints the step rate and where the time goes: per-process CPU time per step (from
/proc), the simulator's own physics time per step (its diagnostics), and the in-process cost of
(de)serializing the messages one step moves. What is left of the wall time per step is the
cross-process round trip (executor wake-ups, DDS transport). In the same run: the bare two-process
ping-pong (benchmarks/pingpong.py, the transport ceiling: message objects, as an rclpy node takes
them by default), the same ping-pong with CDR bytes (`--raw`, as the simulator and the controller
exchange them), the same with the recorder taking both topics (what a recording
costs the transport itself, before any node does any work), lockstep with the recorder on every
topic, and the three nodes composed in one process (`swim --composed`) with and without
recording (the process records, a child of it writing the file, as swim --composed does in
lockstep), and the main command itself (`swim --composed --distance 4`, recording, as
scripts/main.sh runs it: its real-time factor from the summary). The recorder and the energy monitor
yield to the loop as `swim` starts them (`--background-nice`). Targets: lockstep with the recorder >= 0.7 of the
ping-pong rate; composed with the recorder >= 1.5 of it, every /joint_states and /joint_command
period in the main command's bag.

    .venv/bin/python benchmarks/bench_lockstep.py [--seconds 10] [--executor events|single] [--json]
        [--simulator-param NAME:=VALUE ...] [--background-nice N]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT))

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from support.ros import env_for, fresh_domain, listener, nodes, spin_until, unpause  # noqa: E402

from snake_energy.launch.plan import BACKGROUND_NICE  # noqa: E402
from snake_energy.launch.processes import lower_priority  # noqa: E402
from snake_sim import topics  # noqa: E402
from snake_sim.bag.reader import BagReader  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def children_of(pid: int) -> list[int]:
    """The processes ``pid`` has started and that still run."""
    return [int(child) for task in Path(f"/proc/{pid}/task").iterdir()
            for child in (task / "children").read_text().split()]


def cpu_seconds(pid: int) -> float:
    """utime + stime of a process and its threads."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


def steal_seconds() -> list[float]:
    """Per CPU, the time the hypervisor ran something else while this VM's vCPU wanted to run
    (/proc/stat's steal): the part of a slow minute that is the host's, not the code's."""
    lines = [line.split() for line in Path("/proc/stat").read_text().splitlines()]
    return [int(f[8]) / TICK for f in lines if f[0].startswith("cpu") and f[0] != "cpu"]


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


def pingpong(domain: int, seconds: float, raw: bool = False, recorded: bool = False, nice: int = 0) -> float:
    """Round trips per second of the bare two-process ping-pong (benchmarks/pingpong.py; ``raw``: CDR bytes;
    ``recorded``: with the recorder taking both topics, as it takes /joint_states and /joint_command)."""
    script = [sys.executable, str(ROOT / "benchmarks" / "pingpong.py")]
    flags = ["--raw"] if raw else []
    with tempfile.TemporaryDirectory() as tmp:
        recorder = None
        if recorded:
            recorder = subprocess.Popen([sys.executable, "-m", "snake_sim.bag.ros.recorder_node", "-o", f"{tmp}/bag",
                                         "/bench/ping", "/bench/pong"], env=env_for(domain), start_new_session=True,
                                        stderr=subprocess.DEVNULL, preexec_fn=functools.partial(lower_priority, nice))
        pong = subprocess.Popen([*script, "pong", *flags], env=env_for(domain), start_new_session=True)
        try:
            out = subprocess.run([*script, "ping", "--seconds", str(seconds), *flags,
                                  "--subscribers", "2" if recorded else "1"], env=env_for(domain),
                                 capture_output=True, text=True, timeout=120 + seconds, check=True).stdout
        finally:
            pong.terminate()
            pong.wait(timeout=10)
            if recorder is not None:
                recorder.terminate()
                recorder.wait(timeout=60)
        if recorded:
            with BagReader(f"{tmp}/bag") as bag:
                counts = {t: bag.topics[t].message_count if t in bag.topics else 0
                          for t in ("/bench/ping", "/bench/pong")}
            if min(counts.values()) == 0:
                raise RuntimeError(f"the recorder took no ping-pong messages: {counts}")
    return float(json.loads(out.strip().splitlines()[-1])["round_trips_per_s"])


def lockstep(domain: int, seconds: float, recording: bool, composed: bool = False,
             simulator_params: tuple[str, ...] = (), nice: int = 0) -> dict:
    """Steps/s of simulator + controller + monitor (+ recorder of every topic), and CPU per step. Composed,
    the process records itself, as `swim --composed` records in lockstep."""
    status: dict[str, str] = {}

    def on_diag(msg: DiagnosticArray) -> None:
        for st in msg.status:
            if st.name == topics.SIMULATOR_STATUS:
                status.update({kv.key: kv.value for kv in st.values})

    with tempfile.TemporaryDirectory() as tmp, listener(domain) as (node, ex):
        node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
        recorder = None
        if recording and not composed:
            recorder = subprocess.Popen([sys.executable, "-m", "snake_sim.bag.ros.recorder_node", "-o", f"{tmp}/bag",
                                         "--all"], env=env_for(domain), start_new_session=True,
                                        stderr=subprocess.DEVNULL, preexec_fn=functools.partial(lower_priority, nice))
        try:
            # The monitor as swim starts it: on the simulator's applied work, no 1 kHz stream.
            with nodes(domain, {"simulator": ["start_paused:=true", *simulator_params], "controller": [],
                                "energy_monitor": ["energy_source:=applied_work"]},
                       composed=composed, background_nice=nice,
                       record_to=Path(tmp) / "bag" if recording and composed else None) as procs:
                if recording:
                    # In the composed process the recorder takes the busy topics from the nodes.
                    subscribed = [t for t in (topics.JOINT_STATES, topics.JOINT_COMMAND, topics.CLOCK)
                                  if not (composed and t in topics.RECORDED_IN_PROCESS)]

                    def recorder_listens() -> bool:
                        return all("recorder" in {i.node_name for i in node.get_subscriptions_info_by_topic(t)}
                                   for t in subscribed)

                    spin_until(ex, recorder_listens, timeout=60)
                unpause(node, ex)
                spin_until(ex, lambda: int(status.get("steps", 0)) > 500, timeout=60)  # warm-up
                watched = [p.pid for p in (*procs, *([recorder] if recorder else []))]
                # A composed process that records writes its bag from a child (snake_sim.bag.writer_process).
                writers = children_of(procs[0].pid) if composed and recording else []
                watched += writers
                steps0, phys0 = int(status["steps"]), float(status["physics_seconds"])
                cpu0, steal0 = [cpu_seconds(pid) for pid in watched], steal_seconds()
                t0 = time.monotonic()
                spin_until(ex, lambda: False, timeout=seconds)
                wall = time.monotonic() - t0
                cpu1, steal1 = [cpu_seconds(pid) for pid in watched], steal_seconds()
                steps1, phys1 = int(status["steps"]), float(status["physics_seconds"])
        finally:
            if recorder is not None:
                recorder.terminate()
                recorder.wait(timeout=60)
    steps = steps1 - steps0  # diagnostics come once a second: a window of whole seconds
    names = [*(["composed"] if composed else ["simulator", "controller", "energy_monitor"]),
             *(["recorder"] if recorder is not None else []), *(["bag writer"] * len(writers))]
    return {"steps_per_s": steps / wall, "physics_us": 1e6 * (phys1 - phys0) / steps,
            "steal_fraction": [(b - a) / wall for a, b in zip(steal0, steal1, strict=True)],
            "cpu_us_per_step": {n: 1e6 * (b - a) / steps for n, a, b in zip(names, cpu0, cpu1, strict=True)}}


def main_command_run(domain: int) -> dict:
    """The main command as scripts/main.sh runs it (after its bootstrap): the summary's real-time factor
    and how many /joint_states and /joint_command periods its bag lacks."""
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        out = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--composed", "--distance", "4",
                              "--bag", str(bag), "--no-plots", "--json", "--domain-id", str(domain)],
                             env=env_for(domain), capture_output=True, text=True, timeout=600, check=True).stdout
        summary = json.loads(out.strip().splitlines()[-1])
        from snake_sim.ros.cdr import decode_header_stamp

        expected = set(range(0, round(summary["sim_time"] * 1000) * 1_000_000 + 1, 1_000_000))
        with BagReader(bag) as reader:
            stamps = {t: set() for t in (topics.JOINT_STATES, topics.JOINT_COMMAND)}
            for message in reader.messages(list(stamps)):
                stamps[message.topic].add(decode_header_stamp(message.data))
        missing = sum(len(expected - got) for got in stamps.values())
    return {"real_time_factor": summary["sim_time"] / summary["wall_time"], "wall_s": summary["wall_time"],
            "sim_time_s": summary["sim_time"], "missing_periods": missing}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--executor", choices=("events", "single"), default="events")
    parser.add_argument("--json", action="store_true", help="one JSON object on the last line")
    parser.add_argument("--simulator-param", action="append", default=[], metavar="NAME:=VALUE",
                        help="a simulator parameter for every lockstep run (repeatable), e.g. clock_decimation:=1")
    parser.add_argument("--background-nice", type=int, default=BACKGROUND_NICE, metavar="N",
                        help="as swim's: the recorder's and the energy monitor's nice value raised by N "
                             f"(default {BACKGROUND_NICE}, swim's default; 0: as they start)")
    args = parser.parse_args()
    if not 0 <= args.background_nice <= 19:
        parser.error(f"--background-nice must be 0-19, got {args.background_nice}")
    os.environ["SNAKE_EXECUTOR"] = args.executor
    extra, nice = tuple(args.simulator_param), args.background_nice
    ceiling = pingpong(fresh_domain(), args.seconds)
    ceiling_raw = pingpong(fresh_domain(), args.seconds, raw=True)
    ceiling_recorded = pingpong(fresh_domain(), args.seconds, raw=True, recorded=True, nice=nice)
    plain = lockstep(fresh_domain(), args.seconds, recording=False, simulator_params=extra, nice=nice)
    recorded = lockstep(fresh_domain(), args.seconds, recording=True, simulator_params=extra, nice=nice)
    composed = lockstep(fresh_domain(), args.seconds, recording=True, composed=True, simulator_params=extra,
                        nice=nice)
    composed_bare = lockstep(fresh_domain(), args.seconds, recording=False, composed=True, simulator_params=extra,
                             nice=nice)
    main_command = main_command_run(fresh_domain())
    result = {"pingpong_round_trips_per_s": ceiling, "pingpong_raw_round_trips_per_s": ceiling_raw,
              "ratio_recording_raw": recorded["steps_per_s"] / ceiling_raw,
              "pingpong_recorded_round_trips_per_s": ceiling_recorded,
              "ratio_recording_recorded": recorded["steps_per_s"] / ceiling_recorded,
              "steps_per_s": plain["steps_per_s"],
              "steps_per_s_recording": recorded["steps_per_s"], "ratio": plain["steps_per_s"] / ceiling,
              "ratio_recording": recorded["steps_per_s"] / ceiling, "physics_us_per_step": plain["physics_us"],
              "cpu_us_per_step": plain["cpu_us_per_step"],
              "cpu_us_per_step_recording": recorded["cpu_us_per_step"],
              "steps_per_s_composed_recording": composed["steps_per_s"],
              "cpu_us_per_step_composed_recording": composed["cpu_us_per_step"],
              "ratio_composed_recording": composed["steps_per_s"] / ceiling,
              "steps_per_s_composed": composed_bare["steps_per_s"],
              "ratio_composed": composed_bare["steps_per_s"] / ceiling,
              "cpu_us_per_step_composed": composed_bare["cpu_us_per_step"], "main_command": main_command,
              "executor": args.executor,
              "steal_fraction": {"lockstep": plain["steal_fraction"], "recording": recorded["steal_fraction"],
                                 "composed_recording": composed["steal_fraction"]},
              "background_nice": nice}
    ser, de = serialization_cost()
    print(f"bare two-process JointState ping-pong (the transport ceiling): {ceiling:.0f} round trips/s")
    print(f"  the same with CDR bytes, as the simulator and controller exchange them: {ceiling_raw:.0f} round trips/s; "
          f"lockstep + recorder = {recorded['steps_per_s'] / ceiling_raw:.2f} of that")
    print(f"  the same with the recorder taking both topics: {ceiling_recorded:.0f} round trips/s "
          f"= {ceiling_recorded / ceiling_raw:.2f} of the ping-pong with CDR bytes; lockstep + recorder = "
          f"{recorded['steps_per_s'] / ceiling_recorded:.2f} of that")
    for label, run, target in (("lockstep", plain, 0.7), ("lockstep + recorder", recorded, 0.7),
                               ("composed", composed_bare, 1.5), ("composed + recorder", composed, 1.5)):
        print(f"{label:20s}: {run['steps_per_s']:5.0f} steps/s = {run['steps_per_s'] / ceiling:.2f} of the ceiling "
              f"(target >= {target:g}), real-time factor {run['steps_per_s'] / 1000:.2f}")
        print(f"  per step: physics {run['physics_us']:.0f} us; CPU "
              + ", ".join(f"{n} {us:.0f} us" for n, us in run["cpu_us_per_step"].items())
              + "; stolen by the host " + ", ".join(f"{100 * f:.1f} %" for f in run["steal_fraction"]))
    print(f"main command (swim --composed --distance 4, recording): real-time factor "
          f"{main_command['real_time_factor']:.2f}, {main_command['wall_s']:.1f} s of wall time for "
          f"{main_command['sim_time_s']:.1f} s simulated; bag: {main_command['missing_periods']} /joint_states or "
          "/joint_command periods missing")
    print(f"  JointState (de)serialization: {1e6 * ser:.1f} / {1e6 * de:.1f} us each")
    print("  the rest is rclpy's executor and Fast DDS in each process; 2 cores serve 3-4 node processes")
    if args.json:
        print(json.dumps(result))


if __name__ == "__main__":
    main()
