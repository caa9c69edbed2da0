"""Where a composed lockstep step's CPU goes: the simulator, controller and energy monitor in this
process as `swim --composed` runs them (states and commands handed over in the process), with or without
a recorder.

Two runs of --steps lockstep periods each, after a warm-up: one plain, for steps/s and CPU per step
(the process, and of it this thread: the rest is Fast DDS's threads), one under cProfile, whose time
goes into the budget's parts by the function that spent it (a numpy or rclpy built-in counts for the
part of its caller). cProfile slows the Python calls it counts, so the parts are its shares of the
profiled step, scaled to the plain run's CPU per step of this thread.

    .venv/bin/python benchmarks/bench_composed_budget.py [--steps 5000] [--recorder process|in-process] [--json]

With BUDGET_TOP=N in the environment it also prints the N functions of most own time.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# The budget's parts, by the file (and for rclpy's wrappers, the function) that spends the time.
PARTS = (
    ("physics (integrator period)", ("snake_sim/physics/fast.py", "snake_sim/physics/fixed_step.py",
                                     "snake_sim/physics/model.py",
                                     "snake_sim/robot/state.py", "snake_sim/physics/servo.py")),
    ("session bookkeeping", ("snake_sim/engine/", "snake_sim/stamps.py")),
    ("control law (gait, PD)", ("snake_control/controller.py", "snake_control/gait.py", "snake_control/pd.py",
                                "snake_control/offset_schedule.py")),
    ("encode / decode / check", ("snake_sim/ros/cdr.py", "snake_sim/ros/interface.py")),
    ("pose, links, markers, tf, odometry", ("snake_sim/ros/body_messages.py", "snake_sim/robot/geometry.py")),
    ("energy monitor", ("snake_energy/monitor.py", "snake_energy/ros/monitor_node.py", "snake_energy/metrics.py",
                        "snake_sim/ros/publisher_lock.py")),
    ("node callbacks", ("snake_sim/ros/simulator_node.py", "snake_control/ros/controller_node.py")),
    ("publications (rclpy, Fast DDS)", ("rclpy/publisher.py", "publish_raw", "publish")),
    ("executor and hand-off", ("rclpy/", "snake_sim/ros/in_process.py", "spin_once", "create_task")),
    ("recording (the bag writer)", ("snake_sim/bag/", "mcap/", "compress")),
)


def part_of(func: tuple[str, int, str]) -> str | None:
    filename, _, name = func
    for part, keys in PARTS:
        for key in keys:
            if (key.endswith(".py") or key.endswith("/")) and key in filename.replace(os.sep, "/"):
                return part
            if not key.endswith((".py", "/")) and key in name and filename == "~":
                return part
    return None


def budget(profile: cProfile.Profile) -> dict[str, float]:
    """Seconds per part; a built-in without a part of its own is charged to its callers' parts."""
    stats = pstats.Stats(profile).stats
    out: dict[str, float] = {}
    for func, (_, _, tottime, _, callers) in stats.items():
        part = part_of(func)
        if part is not None or not callers:
            out[part or "other"] = out.get(part or "other", 0.0) + tottime
            continue
        for caller, (_, _, caller_tottime, _) in callers.items():
            # callers' entries hold the time this function spent when called from each of them
            owner = part_of(caller) or "other"
            out[owner] = out.get(owner, 0.0) + caller_tottime
    return out


def cpu_of(pid: int | None) -> float:
    """CPU seconds a process has used (/proc; 0 without one)."""
    if pid is None:
        return 0.0
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--recorder", choices=("process", "in-process"), default=None,
                        help="with snake-bag record --all in its own process (as swim --composed runs it in "
                             "realtime) or in this one, writing through a writer process (as in lockstep)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))

    import rclpy

    from snake_control.ros.controller_node import ControllerNode
    from snake_energy.launch.params_file import derived_overrides
    from snake_energy.launch.ros.composed import connect
    from snake_energy.ros.monitor_node import EnergyMonitorNode
    from snake_sim.ros import interface as ros
    from snake_sim.ros.simulator_node import SimulatorNode

    params = ROOT / "config" / "swim.yaml"
    overrides = derived_overrides(params, 1000.0, "lockstep")  # as swim starts them, never reaching the end
    argv = ["bench", "--ros-args", "--params-file", str(params)]
    for node, values in overrides.items():
        for value in values:
            argv += ["-p", f"{node}:{value}"]
    recorder = in_process_recorder = None
    if args.recorder == "process":
        import subprocess
        import tempfile

        from snake_energy.launch.plan import BACKGROUND_NICE
        from snake_energy.launch.processes import lower_priority

        process_bag_dir = tempfile.TemporaryDirectory()
        recorder = subprocess.Popen([sys.executable, "-m", "snake_sim.bag.ros.recorder_node", "-o",
                                     f"{process_bag_dir.name}/bag", "--all"], stderr=subprocess.DEVNULL,
                                    preexec_fn=lambda: lower_priority(BACKGROUND_NICE))
    os.environ.setdefault("RMW_FASTRTPS_PUBLICATION_MODE", "ASYNCHRONOUS")  # as composed runs
    rclpy.init(args=argv)
    nodes = []
    if args.recorder == "in-process":
        import tempfile

        from snake_sim.bag.ros import recorder_node
        from snake_sim.bag.writer_process import BagWriterProcess

        bag_dir = tempfile.TemporaryDirectory()
        record = recorder_node.parse_args(["-o", f"{bag_dir.name}/bag", "--all"])
        writer = recorder_node.open_writer(record, BagWriterProcess())  # as swim --composed records
        in_process_recorder = recorder_node.RecorderNode(writer, [], True, None)
        nodes.append(in_process_recorder)
    nodes += [SimulatorNode(), ControllerNode(), EnergyMonitorNode()]
    executor = ros.make_executor("events")
    for node in nodes:
        executor.add_node(node)
    simulator, controller = nodes[-3], nodes[-2]
    connect(simulator, controller, executor, in_process_recorder, nodes[-1])

    helper = recorder.pid if recorder is not None else writer.proc.pid if in_process_recorder is not None else None

    def run(steps: int, profile: cProfile.Profile | None = None) -> tuple[float, float, float, float, float]:
        """(wall s, process CPU s, this thread's CPU s, physics s, the recorder's or writer's process CPU s)
        over ``steps`` periods."""
        session = simulator.session
        k0, physics0 = session.k, session.physics_seconds
        wall0, cpu0, thread0, helper0 = time.perf_counter(), time.process_time(), time.thread_time(), cpu_of(helper)
        if profile is not None:
            profile.enable()
        ros.spin(executor, lambda: session.k < k0 + steps)
        if profile is not None:
            profile.disable()
        return (time.perf_counter() - wall0, time.process_time() - cpu0, time.thread_time() - thread0,
                session.physics_seconds - physics0, cpu_of(helper) - helper0)

    if recorder is not None:  # the recorder takes both 1 kHz topics before the loop runs
        from snake_sim import topics

        def recording() -> bool:
            return all("recorder" in {i.node_name for i in simulator.get_subscriptions_info_by_topic(t)}
                       for t in (topics.JOINT_STATES, topics.JOINT_COMMAND))

        deadline = time.monotonic() + 60
        simulator.session.paused = True
        while not recording() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        simulator.session.set_paused(False)
    run(1000)  # warm-up: numba's cache, the first allocations
    wall, cpu, thread, physics, helper_cpu = run(args.steps)
    profile = cProfile.Profile()
    run(args.steps, profile)
    parts = budget(profile)
    if os.environ.get("BUDGET_TOP"):
        pstats.Stats(profile).sort_stats("tottime").print_stats(int(os.environ["BUDGET_TOP"]))
    total = sum(parts.values())
    per_step = {part: 1e6 * thread * share / total / args.steps for part, share in parts.items()}
    result = {"steps_per_s": args.steps / wall, "cpu_us_per_step": 1e6 * cpu / args.steps,
              "main_thread_us_per_step": 1e6 * thread / args.steps,
              "dds_threads_us_per_step": 1e6 * (cpu - thread) / args.steps,
              "physics_us_per_step": 1e6 * physics / args.steps, "budget_us_per_step": per_step,
              "helper_process_us_per_step": 1e6 * helper_cpu / args.steps if helper else None}
    where = {"process": "the recorder beside it", "in-process": "the recorder in it"}.get(args.recorder, "no recorder")
    print(f"composed lockstep, n = 10, {where}: "
          f"{result['steps_per_s']:.0f} steps/s, "
          f"{result['cpu_us_per_step']:.0f} us CPU per step: {result['main_thread_us_per_step']:.0f} us in the "
          f"executor's thread, {result['dds_threads_us_per_step']:.0f} us in Fast DDS's threads")
    if helper:
        print(f"  and {result['helper_process_us_per_step']:.0f} us CPU per step in the "
              f"{'recorder' if recorder is not None else 'bag writer'} process, on the other CPU")
    print(f"  the session's integrator.step: {result['physics_us_per_step']:.0f} us per step (wall)")
    print("  the executor thread's step, by part (cProfile shares of the plain run's time):")
    for part, us in sorted(per_step.items(), key=lambda item: -item[1]):
        print(f"    {part:36s} {us:6.1f} us  {100 * us / result['main_thread_us_per_step']:4.1f} %")
    if args.json:
        print(json.dumps(result))
    executor.shutdown()
    for node in nodes:
        node.destroy_node()
    rclpy.try_shutdown()
    if recorder is not None:
        recorder.terminate()
        recorder.wait(timeout=60)
    if in_process_recorder is not None:
        in_process_recorder.writer.close()


if __name__ == "__main__":
    main()
