"""``swim``: start simulator, controller and energy monitor as separate processes, swim, summarise.

No ROS launch system is available as a wheel, so this is the project's launcher: one params file
(config/swim.yaml by default), LOCALHOST discovery and a private domain id unless given, the
initial state and gait period derived from the controller's gait, a clean stop of every child
(also on Ctrl-C / SIGTERM), and a summary (with --json: one JSON object on the last stdout line).
"""

from __future__ import annotations

import argparse
import ctypes
import functools
import json
import math
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import yaml

from snake_sim import defaults
from snake_sim.simulator_config import SimulatorConfig

from .json_output import json_safe

NODES = {
    "simulator": "snake_sim.simulator_node",
    "controller": "snake_control.controller_node",
    "energy_monitor": "snake_energy.monitor_node",
}
GUIDANCE = "snake_control.guidance_node"  # started with --path
RECORDER = "snake_sim.bag.recorder_node"
COMPOSED = "snake_energy.composed"
# Topics the recorder must have subscribed before the simulator is released, so the bag holds t = 0.
RECORDED_BEFORE_START = ("/joint_states", "/joint_command", "/joint_command/gains", "/snake/joint_reference",
                         "/snake/odom", "/snake/applied_work", "/snake/pose", "/snake/links", "/snake/markers",
                         "/clock",
                         "/snake/energy/power", "/snake/energy/energy", "/snake/energy/cot",
                         "/snake/energy/distance", "/snake/energy/p_avg", "/snake/energy/v_bar")

# The simulator's publishers whose first messages (t = 0) every subscriber must get.
SIMULATOR_STATE_TOPICS = ("/joint_states", "/clock", "/snake/odom", "/snake/applied_work", "/snake/pose",
                          "/snake/links", "/snake/markers")
# What the energy monitor subscribes to, by its energy_source.
MONITOR_INPUTS = {"applied_work": ("/snake/applied_work", "/snake/odom"),
                  "joint_states": ("/joint_states", "/joint_command", "/snake/odom")}

PR_SET_PDEATHSIG = 1  # linux/prctl.h
# s of discovery before a domain counts as free: loopback discovery takes < 1 s on a quiet machine, but a
# running lockstep swim saturates both cores and its participants then answered a newcomer too late
# for a 1.5 s listen (a flake of the busy-domain fault test). A busy domain ends the listen early.
DISCOVERY_LISTEN = 2.5
MAX_DOMAIN_ID = 232  # the highest id whose Fast DDS ports fit below 65535 with the default port mapping
MONITOR_CATCH_UP = 60.0  # s after the distance is reached that a lagging energy monitor may take to finish


class LaunchError(RuntimeError):
    pass


def node_parameters(params_file: Path, node: str) -> dict:
    """The parameters a node gets from the file: the ``/**`` wildcard merged with its own section."""
    with params_file.open() as f:
        data = yaml.safe_load(f) or {}
    if not isinstance(data, dict):
        raise LaunchError(f"{params_file}: expected a mapping of node names")
    out: dict = {}
    for key in ("/**", node, f"/{node}"):
        section = data.get(key) or {}
        out.update((section.get("ros__parameters") or {}) if isinstance(section, dict) else {})
    return out


def derived_overrides(params_file: Path, distance: float, mode: str | None = None) -> dict[str, list[str]]:
    """-p overrides computed from the gait so that the three nodes agree (initial state, cycle length), and
    the timing mode when one is given (else the file's)."""
    from snake_control.gait import gait_from_parameters

    c = node_parameters(params_file, "controller")
    n = int(c.get("n", defaults.N_LINKS))
    gait = gait_from_parameters(n, {"gait": defaults.GAIT, "alpha": defaults.ALPHA, "omega": defaults.OMEGA,
                                    "delta": defaults.DELTA, "gamma": defaults.GAMMA, **c})
    phi0, phid0, _ = gait.reference(0.0)
    fmt = lambda v: "[" + ",".join(repr(float(a)) for a in v) + "]"  # noqa: E731
    mode = mode or simulator_mode(params_file)
    return {
        "simulator": [f"initial_joint_positions:={fmt(phi0)}", f"initial_joint_velocities:={fmt(phid0)}",
                      f"stop_distance:={distance!r}", f"mode:={mode}"],
        # No use_sim_time: both work from message stamps, and each would take /clock at 1 kHz for nothing.
        "controller": [],
        "energy_monitor": [f"gait_period:={gait.period!r}",
                           f"command_wait:={monitor_command_wait(mode)}",
                           f"energy_source:={monitor_energy_source(params_file)}"],
    }


def monitor_energy_source(params_file: Path) -> str:
    """``applied_work`` (the simulator's exact work; the monitor then takes no 1 kHz stream) unless the
    params file chooses otherwise: swim always runs our simulator, which publishes it."""
    return str(node_parameters(params_file, "energy_monitor").get("energy_source", "applied_work"))


def odometry_period(params_file: Path) -> float:
    """s between the simulator's /snake/odom messages (what the guidance answers)."""
    sim = node_parameters(params_file, "simulator")
    return int(sim.get("publish_decimation", SimulatorConfig.publish_decimation)) * float(
        sim.get("control_period", SimulatorConfig.control_period))


def simulator_mode(params_file: Path) -> str:
    return str(node_parameters(params_file, "simulator").get("mode", SimulatorConfig.mode))


def monitor_command_wait(mode: str) -> int:
    """-1 (wait for every command: exact and independent of delivery timing) in lockstep; the bounded
    wait in real time, where some states get no command of their own."""
    from .monitor import COMMAND_WAIT

    return -1 if mode == "lockstep" else COMMAND_WAIT


def timing(status: dict[str, str]) -> dict[str, float | int | None]:
    """The simulator's timing figures from its last diagnostics (published once a second)."""
    def number(key: str, kind=float):
        try:
            return kind(status[key])
        except (KeyError, ValueError):
            return None

    steps, physics = number("steps", int), number("physics_seconds")
    return {"late_ticks": number("late_ticks", int), "dropped_periods": number("dropped_periods", int),
            "lateness_p50_s": number("lateness_p50_s"), "lateness_p99_s": number("lateness_p99_s"),
            "max_lateness_s": number("max_lateness_s"),
            "physics_us_per_step": 1e6 * physics / steps if steps and physics is not None else None}


def node_command(node: str, params_file: Path, overrides: list[str]) -> list[str]:
    module = GUIDANCE if node == "guidance" else NODES[node]
    cmd = [sys.executable, "-m", module, "--ros-args", "--params-file", str(params_file)]
    for o in overrides:
        cmd += ["-p", f"{node}:{o}"]  # node-scoped: a params file's node section beats a global -p in rcl
    return cmd


def foreign_nodes(domain: int, listen: float = DISCOVERY_LISTEN) -> list[str]:
    """The nodes already on ``domain`` (after ``listen`` seconds of discovery on this machine)."""
    import rclpy

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    node = rclpy.create_node("swim_domain_check", context=context)
    names: set[str] = set()
    try:
        start = time.monotonic()
        while time.monotonic() < start + listen:
            names |= {f"{ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
                      if name != "swim_domain_check"}
            if names and time.monotonic() > start + 0.3:  # a moment more: name them all
                break
            time.sleep(0.1)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    return sorted(names)


def choose_domain(requested: int | None, environment: str | None, attempts: int = 5) -> int:
    """A domain no other node uses: two swims on one domain would answer each other's states and both
    report the same wrong numbers. A domain the user chose (--domain-id or $ROS_DOMAIN_ID) is checked and
    refused when busy; one chosen here is replaced by another free one."""
    if requested is None and environment:
        try:
            requested = int(environment)
        except ValueError:
            raise LaunchError(f"ROS_DOMAIN_ID must be a whole number, got {environment!r}") from None
        if not 0 <= requested <= MAX_DOMAIN_ID:
            raise LaunchError(f"ROS_DOMAIN_ID must be 0-{MAX_DOMAIN_ID}, got {requested}")
    if requested is not None:
        busy = foreign_nodes(requested)
        if busy:
            raise LaunchError(f"ROS domain {requested} is in use by {', '.join(busy[:4])}"
                              f"{' ...' if len(busy) > 4 else ''} (another swim?); choose another --domain-id")
        return requested
    for _ in range(attempts):
        domain = random.randint(1, 100)
        if not foreign_nodes(domain):
            return domain
    raise LaunchError(f"no free ROS domain found in {attempts} tries; give --domain-id")


def die_with_launcher(launcher_pid: int):
    """A preexec function: the child gets SIGTERM when the launcher dies, however it dies (kill -9
    included; Linux PR_SET_PDEATHSIG), so no node outlives the swim and the recorder still finishes
    its bag. Where prctl is unavailable the child simply keeps running, as before."""
    def preexec() -> None:
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        except (OSError, AttributeError):
            return
        if os.getppid() != launcher_pid:  # the launcher died before prctl took effect
            os.kill(os.getpid(), signal.SIGTERM)

    return preexec


# The processes that close the control loop; --realtime-priority and --cpus apply to them only.
LOOP_NODES = ("simulator", "controller", "composed")


def scheduling(priority: int | None, cpus: set[int] | None):
    """A preexec step: SCHED_FIFO at ``priority`` and/or the CPU set, inherited by every thread the node
    starts (Fast DDS's included) and kept across exec."""
    def apply() -> None:
        if cpus:
            os.sched_setaffinity(0, cpus)
        if priority:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))

    return apply


# The processes that only watch the loop: --background-nice applies to them.
BACKGROUND_NODES = ("recorder", "energy_monitor")
BACKGROUND_NICE = 5  # a third of a nice-0 share: enough to keep up beside three busy groups (docs/ros.md)
AUTOGROUP = Path("/proc/self/autogroup")
AUTOGROUP_RETRY = 0.05  # s; the kernel takes one unprivileged autogroup change per 100 ms system-wide


def lower_priority(nice: int, autogroup: Path = AUTOGROUP, attempts: int = 10) -> None:
    """A preexec step, after the child's setsid: raise its nice value by ``nice`` (every thread it starts
    inherits it) and, where the kernel groups tasks by session (CONFIG_SCHED_AUTOGROUP), its session's
    group's too. With autogroups, each node started in a session of its own competes as one group and a
    thread's nice value only counts inside it: nice alone left the recorder as heavy as the simulator
    (docs/ros.md). Raising either needs no privilege; a kernel without autogroups has no file to write."""
    if nice <= 0:
        return
    os.nice(nice)
    for _ in range(attempts):
        try:
            autogroup.write_text(str(os.getpriority(os.PRIO_PROCESS, 0)))
            return
        except BlockingIOError:  # EAGAIN: another change within the last 100 ms
            time.sleep(AUTOGROUP_RETRY)
        except OSError:  # no autogroups here, or not ours to change
            return


def check_scheduling(priority: int | None, cpus: set[int] | None) -> None:
    """LaunchError (one line) if this machine refuses the setting: try it on a throwaway child."""
    try:
        subprocess.run(["true"], preexec_fn=scheduling(priority, cpus), check=True)
    except (subprocess.SubprocessError, OSError) as exc:
        what = " and ".join(w for w, v in ((f"SCHED_FIFO priority {priority}", priority),
                                             (f"CPUs {sorted(cpus or [])}", cpus)) if v)
        raise LaunchError(f"this machine does not allow {what} ({exc}); it needs CAP_SYS_NICE or an rtprio "
                          "limit (ulimit -r); see docs/ros.md") from None


def parse_cpus(text: str, flag: str = "--cpus") -> set[int]:
    """'1' or '0,1' or '0-3' -> {CPU numbers}; ValueError names what is wrong."""
    cpus: set[int] = set()
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        cpus |= set(range(int(lo), int(hi or lo) + 1))
    allowed = os.sched_getaffinity(0)
    if not cpus or not cpus <= allowed:
        raise ValueError(f"{flag} {text!r}: this process may use CPUs {sorted(allowed)}")
    return cpus


def simulator_placement(text: str) -> tuple[set[int], set[int]]:
    """--simulator-cpus: (the simulator's CPUs, every other process's: the rest of this process's)."""
    try:
        mine = parse_cpus(text, "--simulator-cpus")
    except ValueError as exc:
        raise LaunchError(str(exc) if "may use" in str(exc) else f"--simulator-cpus {text!r} is not a CPU list") \
            from None
    rest = os.sched_getaffinity(0) - mine
    if not rest:
        raise LaunchError(f"--simulator-cpus {text!r} leaves no CPU for the other nodes (this process may use "
                          f"{sorted(os.sched_getaffinity(0))})")
    return mine, rest


def stop_processes(procs: dict[str, subprocess.Popen]) -> None:
    """SIGTERM, then SIGKILL: nobody is left behind. Not SIGINT: a node still importing when a start-up
    fails would print a KeyboardInterrupt traceback; SIGTERM ends it silently, and a running node
    treats SIGTERM as it treats Ctrl-C (ros_interface.stop_on_signals)."""
    for sig, wait in ((signal.SIGTERM, 8.0), (signal.SIGKILL, 3.0)):
        alive = [p for p in procs.values() if p.poll() is None]
        if not alive:
            return
        for p in alive:
            try:
                os.killpg(p.pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        for p in alive:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass


def composed_command(params_file: Path, overrides: dict[str, list[str]]) -> list[str]:
    cmd = [sys.executable, "-m", COMPOSED, "--ros-args", "--params-file", str(params_file)]
    for node in NODES:
        for o in overrides[node]:
            cmd += ["-p", f"{node}:{o}"]
    return cmd


def recorder_command(bag: Path, custom: dict[str, str]) -> list[str]:
    cmd = [sys.executable, "-m", RECORDER, "-o", str(bag), "--all", "--custom-data"]
    cmd += [f"{k}={v}" for k, v in custom.items()]
    # Wall-clock log times, as `ros2 bag record` writes them: distinct and in receive order (sim time
    # would give many messages the same log time; their stamps carry sim time anyway).
    return cmd


def unmatched_by_simulator(expected: dict[str, int], simulator_status: dict[str, str]) -> list[str]:
    """The topics whose simulator publisher has matched fewer subscriptions than ``expected`` (topic ->
    count seen in this process's graph), by the simulator's diagnostics; all of them before its first."""
    from snake_sim import ros_interface as ros

    def matched(topic: str) -> int:
        try:
            return int(simulator_status.get(ros.subscribers_key(topic), "-1"))
        except ValueError:
            return -1

    return [t for t, count in expected.items() if matched(t) < count]


def release(node, executor, procs: dict[str, subprocess.Popen], recording: bool, simulator_status: dict[str, str],
            energy_source: str = "applied_work", timeout: float = 60.0) -> None:
    """Unpause the simulator once the controller, the monitor, the guidance (if any) and (if recording) the
    recorder listen, and the simulator's own publishers have matched every one of their subscriptions
    (``simulator_status``: its diagnostics, kept up to date by the caller). Discovery is seen from each
    side separately: a subscription this process sees may not be matched by the simulator yet, and a
    message sent then is lost (a monitor that missed t = 0 counted its energy from the next pose)."""
    from std_srvs.srv import SetBool

    def subscriptions(topic: str):
        return node.get_subscriptions_info_by_topic(topic)

    def subscribers(topic: str) -> set[str]:
        return {i.node_name for i in subscriptions(topic)}

    ours = set(procs) | {"controller", "energy_monitor", "simulator", "guidance", "recorder", node.get_name()}

    def listening() -> bool:
        if "controller" not in subscribers("/joint_states"):
            return False
        if not all("energy_monitor" in subscribers(t) for t in MONITOR_INPUTS.get(energy_source, ("/snake/odom",))):
            return False
        if "guidance" in procs and ("guidance" not in subscribers("/snake/odom")
                                    or "controller" not in subscribers("/snake/joint_offset")
                                    or "controller" not in subscribers("/snake/joint_offset_stamped")):
            return False
        return not recording or all("recorder" in subscribers(t) for t in RECORDED_BEFORE_START)

    def unmatched() -> list[str]:
        expected = {t: sum(1 for i in subscriptions(t) if i.node_name in ours) for t in SIMULATOR_STATE_TOPICS}
        return unmatched_by_simulator(expected, simulator_status)

    def ready() -> bool:
        return listening() and not unmatched()

    client = node.create_client(SetBool, "/simulator/pause")
    deadline = time.monotonic() + timeout
    while not (ready() and client.service_is_ready()):
        executor.spin_once(timeout_sec=0.05)
        dead = [k for k, p in procs.items() if p.poll() is not None]
        if dead:
            raise LaunchError(f"node(s) {', '.join(dead)} exited during start-up")
        if time.monotonic() > deadline:
            waiting = unmatched()
            raise LaunchError("the nodes did not come up (no subscriptions / pause service) within "
                              f"{timeout:g} s" + (f"; the simulator has not matched {', '.join(waiting)}"
                                                  if listening() and waiting else ""))
    # The other nodes' publishers (controller, guidance, monitor) matched in the same discovery round;
    # their first messages answer the simulator's, so a short margin covers their side.
    settle = time.monotonic() + 0.5
    while time.monotonic() < settle:
        executor.spin_once(timeout_sec=0.05)
    future = client.call_async(SetBool.Request(data=False))
    while not future.done():
        executor.spin_once(timeout_sec=0.05)
        if time.monotonic() > deadline + 10:
            raise LaunchError("the simulator's pause service did not answer")


def watch(distance: float, time_limit: float, procs: dict[str, subprocess.Popen], quiet: bool,
          recording: bool = False, duration: float | None = None, path=None,
          energy_source: str = "applied_work") -> dict:
    """Release the simulator, then follow the run from the energy monitor's topics until the distance,
    ``duration`` seconds of simulated time (the simulator is paused there) or the wall-time limit."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import PoseStamped
    from std_msgs.msg import Float64
    from std_srvs.srv import SetBool

    from snake_sim import cdr, stamps
    from snake_sim import ros_interface as ros

    latest: dict[str, float] = {}
    errors: list[str] = []
    sim_status: dict[str, str] = {}
    heard = {"energy": time.monotonic()}  # when the monitor last published

    def on_energy(name: str, value: float) -> None:
        latest[name] = value
        heard["energy"] = time.monotonic()

    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("swim_launcher", context=context)
    try:
        # Raw bytes on the EventsExecutor: the launcher takes about 10 messages per pose (50 Hz), and as
        # message objects on the classic executor they cost it 78 us of CPU per realtime period, in bursts
        # that delayed the simulator's ticks (docs/ros.md).
        def on_raw(topic: str, decode, handle, data: bytes) -> None:
            try:
                value = decode(data)
            except cdr.CdrError as exc:
                node.get_logger().warn(f"ignored a malformed {topic} message: {exc}", throttle_duration_sec=5.0)
                return
            handle(value)

        for name in ("distance", "energy", "cot", "p_avg", "v_bar"):  # what the summary reports
            topic = f"{ros.ENERGY_PREFIX}/{name}"
            node.create_subscription(Float64, topic, functools.partial(
                on_raw, topic, cdr.decode_float64, functools.partial(on_energy, name)), ros.QOS_STREAM, raw=True)
        # Progress from the decimated pose (50 Hz; its last one is stamped at the stop), never from the
        # 1 kHz /clock: following that cost the launcher about a third of a core.
        node.create_subscription(PoseStamped, ros.TOPIC_POSE, functools.partial(
            on_raw, ros.TOPIC_POSE, cdr.decode_header_stamp,
            lambda ns: latest.__setitem__("sim_time", stamps.stamp_seconds(ns))), 10, raw=True)

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.level == DiagnosticStatus.ERROR and st.message not in errors:
                    errors.append(f"{st.name}: {st.message}")
                if st.name == "underwater_snake/simulator":
                    sim_status.update({kv.key: kv.value for kv in st.values})

        node.create_subscription(DiagnosticArray, ros.TOPIC_DIAGNOSTICS, on_diag, 10)
        guidance: dict[str, str] = {}

        def on_guidance(msg: DiagnosticArray) -> None:
            if guidance.get("complete") == "True":
                return  # the path ended at the first complete status; later ones come from the run-out
            for st in msg.status:
                guidance.update({kv.key: kv.value for kv in st.values})
                guidance["sim_time"] = repr(ros.time_seconds(msg.header.stamp))

        if path is not None:
            node.create_subscription(DiagnosticArray, ros.TOPIC_GUIDANCE, on_guidance, ros.QOS_DEEP)
        executor = ros.make_executor(context=context)
        executor.add_node(node)
        release(node, executor, procs, recording, sim_status, energy_source)
        pause = node.create_client(SetBool, "/simulator/pause")
        start = time.monotonic()
        reached_at = None
        last_print = start
        while True:
            executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            dead = [k for k, p in procs.items() if p.poll() is not None]
            if dead:
                raise LaunchError(f"node(s) {', '.join(dead)} exited early (code "
                                  f"{', '.join(str(procs[k].returncode) for k in dead)})")
            if errors:
                raise LaunchError("; ".join(errors))
            if reached_at is None and path is None and latest.get("distance", 0.0) >= distance - 1e-9:
                reached_at = now
            if reached_at is None and guidance.get("complete") == "True":
                reached_at = now
                pause.call_async(SetBool.Request(data=True))  # the path is done: the simulator stops
            if reached_at is None and duration is not None and latest.get("sim_time", 0.0) >= duration:
                reached_at = now
                pause.call_async(SetBool.Request(data=True))  # the duration is up: the simulator stops
            # The simulator has stopped; a monitor that lags the run still works through its queue and
            # publishes as it goes: wait until it has been quiet for a second (at most MONITOR_CATCH_UP).
            if reached_at is not None and (now - heard["energy"] > 1.0 or now - reached_at > MONITOR_CATCH_UP):
                break
            if now - start > time_limit:
                break
            if not quiet and now - last_print > 5.0:
                last_print = now
                where = (f"cross-track {float(guidance.get('cross_track_error', 'nan')):+.3f} m, segment "
                         f"{guidance.get('segment', '0')}" if path is not None else
                         f"distance = {latest.get('distance', 0.0):.3f} m")
                print(f"  t = {latest.get('sim_time', 0.0):7.2f} s  {where}", file=sys.stderr, flush=True)
        wall = time.monotonic() - start
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
    sim_time = latest.get("sim_time", 0.0)
    out = {
        "v_bar": latest.get("v_bar", math.nan), "p_avg": latest.get("p_avg", math.nan),
        "energy": latest.get("energy", math.nan), "cot": latest.get("cot", math.nan),
        "distance": latest.get("distance", 0.0), "sim_time": sim_time, "wall_time": wall,
        "real_time_factor": sim_time / wall if wall > 0 else math.nan,
        "reached": latest.get("distance", 0.0) >= distance - 1e-9, "timing": timing(sim_status),
    }
    if path is not None:
        complete = guidance.get("complete") == "True"
        energy = out["energy"]
        out.update(reached=complete, ended="path complete" if complete else "time limit",
                   path_time=float(guidance.get("sim_time", "nan")), path_length=path.length,
                   waypoints_reached=int(guidance.get("waypoints_reached", 0)),
                   cross_track_final=float(guidance.get("cross_track_error", "nan")),
                   energy_per_meter=energy / path.length)
    return out


def format_summary(s: dict, distance: float) -> str:
    if "path_length" in s:
        head = [f"swim: path {'complete' if s['reached'] else 'NOT complete'} ({s['waypoints_reached']} waypoints "
                f"reached, {s['path_length']:.3f} m of path, at t = {s['path_time']:.3f} s)",
                f"  cross-track error:      {s['cross_track_final']:+.4f} m at the end",
                f"  energy per metre:       {s['energy_per_meter']:.4f} J/m of path"]
    else:
        head = []
    nodes = f"three nodes{' in one process' if s.get('composed') else ''}{' and guidance' if head else ''}"
    first = (f"  ({nodes}, {s.get('mode', 'lockstep')} through ROS 2 topics)" if head else
             f"swim: {'reached' if s['reached'] else 'did NOT reach'} {distance:g} m ({nodes}, "
             f"{s.get('mode', 'lockstep')} through ROS 2 topics)")
    return "\n".join(head + [
        first,
        f"  forward velocity v_bar: {s['v_bar']:.4f} m/s  (last complete gait cycle)",
        f"  average power P_avg:    {s['p_avg']:.4f} W    (last complete gait cycle)",
        f"  energy:                 {s['energy']:.4f} J    (from t = 0, start-up included)",
        f"  cost of transportation: {s['cot']:.5f}",
        f"  distance:               {s['distance']:.4f} m",
        f"  simulated time:         {s['sim_time']:.3f} s",
        f"  wall time:              {s['wall_time']:.2f} s  (real-time factor {s['real_time_factor']:.2f})",
    ])


def default_params_file() -> Path:
    from snake_sim.params import config_dir

    return config_dir() / "swim.yaml"


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="swim", description="Run simulator, controller and energy monitor "
                                     "as separate ROS 2 processes until the robot has swum --distance.")
    parser.add_argument("--params-file", type=Path, default=None, help="ROS params file (default config/swim.yaml)")
    parser.add_argument("--distance", type=float, default=defaults.DISTANCE, help=f"m (default {defaults.DISTANCE:g})")
    parser.add_argument("--time-limit", type=float, default=600.0, help="wall-clock seconds (default 600)")
    parser.add_argument("--mode", choices=("lockstep", "realtime"), default=None,
                        help="simulator timing mode (default: the params file's, lockstep)")
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this many seconds of simulated time (or at --distance, if sooner)")
    parser.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID or random)")
    parser.add_argument("--json", action="store_true", help="summary as one JSON object on the last line")
    parser.add_argument("--log-dir", type=Path, default=None, help="write each node's output to DIR/<node>.log")
    parser.add_argument("--bag", type=Path, default=None,
                        help="record every topic to this bag directory (default bags/swim_<date>_<time>)")
    parser.add_argument("--no-bag", action="store_true", help="do not record")
    parser.add_argument("--composed", action="store_true",
                        help="run the three nodes in one process on one executor (the recorder beside it): "
                             "fastest offline; the default is separate processes, as `ros2 run` starts them")
    parser.add_argument("--path", type=Path, default=None, metavar="FILE.yaml",
                        help="follow this path with the guidance node (docs/guidance.md); the swim ends when the "
                             "path is complete (--distance is then not used)")
    parser.add_argument("--initial-pose", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"),
                        help="the robot's start: CM position (m) and heading (deg)")
    parser.add_argument("--realtime-priority", type=int, default=None, metavar="P",
                        help="run the simulator and controller with SCHED_FIFO priority P (1-98; off by default; "
                             "needs CAP_SYS_NICE)")
    parser.add_argument("--cpus", default=None, metavar="LIST",
                        help="pin the simulator and controller to these CPUs (e.g. 1 or 0,1 or 0-1)")
    parser.add_argument("--background-nice", type=int, default=BACKGROUND_NICE, metavar="N",
                        help="raise the nice value of the recorder and the energy monitor, which only watch the "
                             f"loop, by N (0-19, default {BACKGROUND_NICE}; 0 leaves them as they are): they yield "
                             "the CPU to the simulator and the controller when both cores are busy")
    parser.add_argument("--simulator-cpus", default=None, metavar="LIST",
                        help="the simulator alone on these CPUs, every other node, the recorder and this launcher "
                             "on the rest (no privilege needed; realtime at 1 ms: p99 lateness about 0.5 ms instead "
                             "of 0.8-0.9 in calm minutes, docs/ros.md)")
    args = parser.parse_args(argv)
    if not (args.distance > 0 and math.isfinite(args.distance)):
        parser.error("--distance must be > 0")
    if not args.time_limit > 0:
        parser.error("--time-limit must be > 0")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        parser.error("--duration must be > 0 s")
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        parser.error(f"--domain-id must be 0-{MAX_DOMAIN_ID} (ROS 2 with the default discovery ports), "
                     f"got {args.domain_id}")
    params_file = (args.params_file or default_params_file()).resolve()
    if not params_file.is_file():
        parser.error(f"params file not found: {params_file}")
    path = None
    if args.path is not None:
        from snake_control.guidance import GuidanceError, PathSpec

        try:
            path = PathSpec.from_mapping(yaml.safe_load(args.path.read_text()))
        except (OSError, yaml.YAMLError, GuidanceError) as exc:
            parser.error(f"--path {args.path}: {exc}")
    if args.initial_pose is not None and not all(math.isfinite(v) for v in args.initial_pose):
        parser.error("--initial-pose must be three finite numbers")
    if not 0 <= args.background_nice <= 19:
        parser.error(f"--background-nice must be 0-19, got {args.background_nice}")
    if args.realtime_priority is not None and not 1 <= args.realtime_priority <= 98:
        parser.error(f"--realtime-priority must be 1-98, got {args.realtime_priority}")
    try:
        cpus = parse_cpus(args.cpus) if args.cpus else None
    except ValueError as exc:
        parser.error(str(exc) if "--cpus" in str(exc) else f"--cpus {args.cpus!r} is not a CPU list")
    if args.realtime_priority or cpus:
        try:
            check_scheduling(args.realtime_priority, cpus)
        except LaunchError as exc:
            parser.error(str(exc))
    placement = None
    if args.simulator_cpus is not None:
        if cpus:
            parser.error("--cpus and --simulator-cpus both place the simulator: give one")
        try:
            placement = simulator_placement(args.simulator_cpus)
            check_scheduling(None, placement[0])
        except LaunchError as exc:
            parser.error(str(exc))
    loop_scheduling = scheduling(args.realtime_priority, cpus)

    def loop_preexec(owned, name: str):
        def preexec() -> None:
            owned()
            if name in LOOP_NODES:
                loop_scheduling()
            if placement is not None:
                os.sched_setaffinity(0, placement[0] if name in ("simulator", "composed") else placement[1])
            if name in BACKGROUND_NODES:
                lower_priority(args.background_nice)

        return preexec

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        os.environ["ROS_DOMAIN_ID"] = str(choose_domain(args.domain_id, os.environ.get("ROS_DOMAIN_ID")))
    except LaunchError as exc:
        parser.error(str(exc))
    try:
        mode = args.mode or simulator_mode(params_file)
        overrides = derived_overrides(params_file, args.distance, mode)
        common = node_parameters(params_file, "energy_monitor")
    except (LaunchError, ValueError, yaml.YAMLError) as exc:
        parser.error(f"{params_file}: {exc}")
    overrides["simulator"].append("start_paused:=true")  # released once every listener is matched
    if args.initial_pose is not None:
        x, y, yaw = args.initial_pose
        overrides["simulator"].append(f"initial_pose:=[{x!r},{y!r},{math.radians(yaw)!r}]")
    if path is not None:
        overrides["simulator"] = [o for o in overrides["simulator"] if not o.startswith("stop_distance")]
        overrides["simulator"].append("stop_distance:=0.0")  # the path decides when the swim ends
        overrides["guidance"] = [f"path_file:={args.path.resolve()}", "pause_on_complete:=true"]
        if mode == "lockstep":  # the controller waits for each odometry's offset: deterministic, as path_swim
            overrides["controller"].append(f"joint_offset_sync_period:={odometry_period(params_file)!r}")
    bag = None
    custom: dict[str, str] = {}
    if not args.no_bag:
        bag = (args.bag or Path("bags") / time.strftime("swim_%Y%m%d_%H%M%S")).resolve()
        if bag.exists():
            parser.error(f"bag directory exists: {bag}")
        blocking = next((p for p in bag.parents if p.exists()), None)
        if blocking is not None and not blocking.is_dir():
            parser.error(f"cannot record to {bag}: {blocking} is a file, not a directory")
        if blocking is not None and not os.access(blocking, os.W_OK):
            parser.error(f"cannot record to {bag}: {blocking} is not writable")
        gait_period = next(o.split(":=", 1)[1] for o in overrides["energy_monitor"] if o.startswith("gait_period"))
        custom = {"gait_period": gait_period, "n": str(common.get("n", defaults.N_LINKS)),
                  "preset": str(common.get("preset", defaults.PRESET)), "params_file": str(params_file),
                  "distance": repr(args.distance), "command_wait": str(monitor_command_wait(mode)),
                  "energy_source": monitor_energy_source(params_file)}
        if path is not None:  # the bag analysis draws the path and counts energy per metre of it
            custom.update(path_waypoints=json.dumps([list(p) for p in path.waypoints]), path_file=str(args.path))

    procs: dict[str, subprocess.Popen] = {}
    recorder_log = None
    stopping = {"signal": None}

    def on_signal(signum, _frame):
        stopping["signal"] = signum
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGHUP, on_signal)  # a closed terminal stops the swim cleanly, as Ctrl-C does
    owned = die_with_launcher(os.getpid())
    if args.log_dir:
        args.log_dir.mkdir(parents=True, exist_ok=True)
    try:
        if bag is not None:
            bag.parent.mkdir(parents=True, exist_ok=True)
        if bag is not None:
            # Its last line says why it stopped (a full disk): kept in a file, shown if it dies early.
            out = (args.log_dir / "recorder.log").open("w+") if args.log_dir else tempfile.TemporaryFile("w+")
            recorder_log = out
            procs["recorder"] = subprocess.Popen(recorder_command(bag, custom), stdout=out, stderr=subprocess.STDOUT,
                                                 start_new_session=True, env=os.environ.copy(),
                                                 preexec_fn=loop_preexec(owned, "recorder"))
        if args.composed:
            # The recorder stays a process of its own, on the other core: with it inside, the composed
            # main command ran at a real-time factor of 1.61-1.70; beside it, 1.78-1.97 (docs/ros.md).
            out = (args.log_dir / "composed.log").open("w") if args.log_dir else subprocess.DEVNULL
            procs["composed"] = subprocess.Popen(composed_command(params_file, overrides), stdout=out,
                                                 stderr=subprocess.STDOUT if args.log_dir else None,
                                                 start_new_session=True, env=os.environ.copy(),
                                                 preexec_fn=loop_preexec(owned, "composed"))
        else:
            for node in NODES:
                out = (args.log_dir / f"{node}.log").open("w") if args.log_dir else subprocess.DEVNULL
                procs[node] = subprocess.Popen(node_command(node, params_file, overrides[node]), stdout=out,
                                               stderr=subprocess.STDOUT if args.log_dir else None,
                                               start_new_session=True, env=os.environ.copy(),
                                               preexec_fn=loop_preexec(owned, node))
        if path is not None:
            out = (args.log_dir / "guidance.log").open("w") if args.log_dir else subprocess.DEVNULL
            procs["guidance"] = subprocess.Popen(node_command("guidance", params_file, overrides["guidance"]),
                                                 stdout=out, stderr=subprocess.STDOUT if args.log_dir else None,
                                                 start_new_session=True, env=os.environ.copy(),
                                                 preexec_fn=loop_preexec(owned, "guidance"))
        if placement is not None:
            os.sched_setaffinity(0, placement[1])  # the launcher follows progress beside the other nodes
        summary = watch(args.distance, args.time_limit, procs, quiet=args.json, recording=bag is not None,
                        duration=args.duration, path=path, energy_source=monitor_energy_source(params_file))
    except KeyboardInterrupt:
        print("swim: interrupted; stopping the nodes", file=sys.stderr)
        stop_all(procs)  # interrupted: no waiting for the recorder's backlog
        return 130
    except LaunchError as exc:
        stop_all(procs)
        print(f"swim: {exc}", file=sys.stderr)
        recorder = procs.get("recorder")
        if recorder is not None and recorder.returncode not in (None, 0, -signal.SIGINT, -signal.SIGTERM):
            print(f"swim: {last_line(recorder_log)}", file=sys.stderr)
        return 1
    stop_all(procs, bag)
    summary["params_file"] = str(params_file)
    summary["mode"] = mode
    summary["composed"] = args.composed
    if bag is not None:
        summary["bag"] = str(bag)
        summary["analysis"] = analyze_bag(bag)
    if args.json:
        print(json.dumps(json_safe(summary)))
    else:
        print(format_summary(summary, args.distance))
        if bag is not None:
            from .analyze import format_summary as format_analysis

            print(f"bag: {bag}")
            analysis = summary["analysis"]
            print(format_analysis(analysis) if "error" not in analysis else f"  analysis failed: {analysis['error']}")
            if analysis.get("plots"):
                print(f"  plots: {Path(analysis['plots'][0]).parent}")
    ran_its_time = args.duration is not None and summary["sim_time"] >= args.duration - 0.05
    return 0 if summary["reached"] or ran_its_time else 1


def wait_until_recorded(bag: Path, quiet: float = 1.0, limit: float = 120.0) -> None:
    """Wait while the recorder is still writing a backlog: it can fall seconds behind a fast lockstep
    run, and what its publishers still hold is lost when they exit. The bag file grows by a chunk
    (64 KiB, ~0.1 s of the swim's traffic) at a time, so ``quiet`` seconds without growth mean
    caught up."""
    files = sorted(bag.glob("*.mcap"))
    if not files:
        return
    last_size, last_change, start = -1, time.monotonic(), time.monotonic()
    while time.monotonic() - start < limit:
        size = sum(f.stat().st_size for f in sorted(bag.glob("*.mcap")))
        now = time.monotonic()
        if size != last_size:
            last_size, last_change = size, now
        elif now - last_change >= quiet:
            return
        time.sleep(0.1)


def last_line(log) -> str:
    """The last non-empty line a child wrote to ``log`` (an open text file), or a placeholder."""
    try:
        log.flush()
        log.seek(0)
        lines = [line.strip() for line in log.read().splitlines() if line.strip()]
    except (OSError, ValueError):
        lines = []
    return lines[-1] if lines else "(the recorder said nothing)"


def stop_all(procs: dict[str, subprocess.Popen], bag: Path | None = None) -> None:
    """The recorder first, while the (idle) nodes are still alive: their reliable writers keep what the
    recorder has not received yet and deliver it while it drains. A node stopped first takes those
    samples with it (a starved recorder lost the last 0.8 s of /snake/odom that way on a loaded CI
    machine). Then the nodes."""
    recorder = procs.pop("recorder", None)
    if recorder is not None:
        if bag is not None and recorder.poll() is None:
            wait_until_recorded(bag)
        if recorder.poll() is None:
            os.killpg(recorder.pid, signal.SIGTERM)
            try:
                recorder.wait(timeout=120)
            except subprocess.TimeoutExpired:
                stop_processes({"recorder": recorder})
    stop_processes(procs)
    if recorder is not None:
        procs["recorder"] = recorder


def analyze_bag(bag: Path) -> dict:
    from .analyze import AnalysisError, analyze, plot

    try:
        summary, data = analyze(bag, None, None, None)
        out = bag / "analysis"
        out.mkdir(exist_ok=True)
        summary["plots"] = [str(p) for p in plot(data, out)]
    except AnalysisError as exc:
        return {"error": str(exc)}
    return json_safe(summary)


if __name__ == "__main__":
    sys.exit(main())
