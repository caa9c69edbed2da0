"""The swim's plan: arguments and params file in, a frozen :class:`SwimPlan` out (which processes, with
which command lines and overrides, what the bag's custom data says, what ends the swim). Pure: it
reads files but starts no process and touches no ROS, so every rule here is unit-tested directly.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from snake_control.guidance import GuidanceError, PathSpec
from snake_energy.launch.errors import LaunchError
from snake_energy.launch.params_file import (
    derived_overrides,
    external_controller_topics,
    gait_period,
    monitor_command_wait,
    monitor_energy_source,
    node_parameters,
    odometry_period,
    simulator_mode,
    unknown_parameters,
)
from snake_sim import defaults
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.robot.params import config_dir

NODE_MODULES = {
    "simulator": "snake_sim.ros.simulator_node",
    "controller": "snake_control.ros.controller_node",
    "energy_monitor": "snake_energy.ros.monitor_node",
    "guidance": "snake_control.ros.guidance_node",  # with --path
    "recorder": "snake_sim.bag.ros.recorder_node",
    "composed": "snake_energy.launch.ros.composed",  # simulator, controller and monitor in one process
}
CLOSED_LOOP = ("simulator", "controller", "energy_monitor")  # what --composed puts in one process
DOMAIN_CHECK_NODE = "swim_domain_check"  # the launcher's listener while it chooses a domain
RECORDER_NODE = "recorder"  # the recorder's node name, in a process of its own or in the composed one
LOOP_NODES = ("simulator", "controller", "composed")  # --realtime-priority and --cpus apply to these
BACKGROUND_NODES = ("recorder", "energy_monitor")  # they only watch the loop: --background-nice
# A third of a nice-0 share: enough to keep the recorder up beside three busy groups (docs/ros.md).
BACKGROUND_NICE = 5
MAX_DOMAIN_ID = 232  # the highest id whose Fast DDS ports fit below 65535 with the default port mapping
MAX_CPU = 4096  # a CPU number beyond any machine's: a longer list is a typing error, refused before it is built
DEFAULT_TIME_LIMIT = 600.0  # s of wall time
REALTIME_MARGIN = 60.0  # s of wall time beyond a realtime duration: start-up, release, the bag's analysis


@dataclass(frozen=True)
class NodeSpec:
    """One child process: its name, command line and whether it writes the swim's bag."""
    name: str
    argv: tuple[str, ...]
    records: bool = False  # writes the swim's bag (the recorder, or a composed process that records)


@dataclass(frozen=True)
class Scheduling:
    """Where and how the nodes run: real-time priority, CPUs and the background nice."""
    realtime_priority: int | None = None  # SCHED_FIFO for the loop nodes
    loop_cpus: frozenset[int] | None = None  # the loop nodes' CPUs (--cpus)
    simulator_cpus: frozenset[int] | None = None  # the simulator alone here (--simulator-cpus) ...
    other_cpus: frozenset[int] | None = None  # ... and every other process here
    background_nice: int = BACKGROUND_NICE

    def cpus_for(self, node: str) -> frozenset[int] | None:
        """The CPUs ``node`` is placed on (None: any)."""
        if self.simulator_cpus is not None:
            return self.simulator_cpus if node in ("simulator", "composed") else self.other_cpus
        return self.loop_cpus if node in LOOP_NODES else None

    def priority_for(self, node: str) -> int | None:
        """The SCHED_FIFO priority of ``node`` (None: normal scheduling)."""
        return self.realtime_priority if node in LOOP_NODES else None

    def nice_for(self, node: str) -> int:
        """The nice value of ``node``."""
        return self.background_nice if node in BACKGROUND_NODES else 0


@dataclass(frozen=True)
class SwimPlan:
    """Everything swim does, decided before any process starts."""
    params_file: Path
    mode: str
    distance: float  # m; not used with a path
    duration: float | None  # s of simulated time
    time_limit: float  # s of wall time
    composed: bool
    energy_source: str
    gait_period: float  # s
    nodes: tuple[NodeSpec, ...]  # in start order
    scheduling: Scheduling
    bag: Path | None = None
    custom_data: Mapping[str, str] = field(default_factory=dict)
    path: object | None = None  # snake_control.guidance.PathSpec
    json: bool = False
    log_dir: Path | None = None
    plots: bool = True  # the bag analysis draws its plots
    domain_id: int | None = None  # as asked; None: $ROS_DOMAIN_ID or a free one
    warnings: tuple[str, ...] = ()  # one line each, printed before the swim starts
    # hardware_interface topic_based: the (commands, states) topics of a controller from outside the swim
    # (the controller manager with TopicBasedSystem), which must be there before the release; None: the
    # suite's controller drives the simulator.
    external_controller: tuple[str, str] | None = None

    @property
    def recording(self) -> bool:
        """Whether the swim writes a bag."""
        return self.bag is not None

    @property
    def recorder(self) -> str | None:
        """The process that writes the bag: the recorder, or the composed process that records too."""
        return next((n.name for n in self.nodes if n.records), None)

    def node(self, name: str) -> NodeSpec:
        """The child named ``name``."""
        return next(n for n in self.nodes if n.name == name)


def node_command(node: str, params_file: Path, overrides: Sequence[str]) -> list[str]:
    """A node's command line: its module with the params file and ``-p`` overrides."""
    cmd = [sys.executable, "-m", NODE_MODULES[node], "--ros-args", "--params-file", str(params_file)]
    for o in overrides:
        cmd += ["-p", f"{node}:{o}"]  # node-scoped: a params file's node section beats a global -p in rcl
    return cmd


def composed_command(params_file: Path, overrides: Mapping[str, Sequence[str]],
                     bag: Path | None = None) -> list[str]:
    """The composed process; with ``bag`` it records too, as the recorder would (:func:`recording_args`)."""
    cmd = [sys.executable, "-m", NODE_MODULES["composed"], *(recording_args(bag) if bag is not None else ()),
           "--ros-args", "--params-file", str(params_file)]
    for node in CLOSED_LOOP:
        for o in overrides[node]:
            cmd += ["-p", f"{node}:{o}"]
    return cmd


def recorder_command(bag: Path, custom: Mapping[str, str]) -> list[str]:
    """The recorder's command line; the custom data goes in :func:`custom_data_file` (written before the
    start), since a long path's waypoints do not fit a command line. Wall-clock log times, as
    `ros2 bag record` writes them: distinct and in receive order (sim time would give many messages the
    same log time; their stamps carry sim time anyway)."""
    return [sys.executable, "-m", NODE_MODULES["recorder"], *recording_args(bag)]


def recording_args(bag: Path) -> list[str]:
    """What to record and where, for the recorder and for a composed process that records."""
    return ["-o", str(bag), "--all", "--custom-data-file", str(custom_data_file(bag))]


def custom_data_file(bag: Path) -> Path:
    """Where the launcher hands the recorder its custom data: the temporary directory, not beside the
    bag, so that a full disk there is reported by the recorder as for the bag itself."""
    key = hashlib.sha256(str(bag).encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"underwater_snake_custom_data_{key}.yaml"


def parse_cpus(text: str, allowed: set[int], flag: str = "--cpus") -> frozenset[int]:
    """'1' or '0,1' or '0-3' -> CPU numbers; LaunchError (one line) if malformed or not all ``allowed``."""
    cpus: set[int] = set()
    try:
        for part in text.split(","):
            lo, _, hi = part.strip().partition("-")
            first, last = int(lo), int(hi or lo)
            if not 0 <= first <= last <= MAX_CPU:
                raise ValueError
            cpus.update(range(first, last + 1))
    except ValueError:
        raise LaunchError(f"{flag} {text!r} is not a CPU list (e.g. 1, 0,1 or 0-1)") from None
    if not cpus or not cpus <= allowed:
        raise LaunchError(f"{flag} {text!r}: this process may use CPUs {sorted(allowed)}")
    return frozenset(cpus)


def scheduling_from(args: argparse.Namespace, allowed: set[int], mode: str = "lockstep") -> Scheduling:
    """The processes' placement and priorities. In realtime on two or more CPUs the simulator runs alone
    on the last one and everything else on the rest (its deadlines then wait for no other node's turn;
    benchmarks/bench_realtime.py), unless --no-pin, --cpus or --simulator-cpus say otherwise."""
    if not 0 <= args.background_nice <= 19:
        raise LaunchError(f"--background-nice must be 0-19, got {args.background_nice}")
    if args.realtime_priority is not None and not 1 <= args.realtime_priority <= 98:
        raise LaunchError(f"--realtime-priority must be 1-98, got {args.realtime_priority}")
    loop = parse_cpus(args.cpus, allowed) if args.cpus else None
    simulator = other = None
    placed = args.simulator_cpus
    if placed is not None and args.no_pin:
        raise LaunchError("--no-pin and --simulator-cpus contradict each other: give one")
    if placed is None and mode == "realtime" and not args.no_pin and not loop and len(allowed) >= 2:
        placed = str(max(allowed))
    if placed is not None:
        if loop:
            raise LaunchError("--cpus and --simulator-cpus both place the simulator: give one")
        simulator = parse_cpus(placed, allowed, "--simulator-cpus")
        other = frozenset(allowed - simulator)
        if not other:
            raise LaunchError(f"--simulator-cpus {placed!r} leaves no CPU for the other nodes "
                              f"(this process may use {sorted(allowed)})")
    return Scheduling(args.realtime_priority, loop, simulator, other, args.background_nice)


def checked_bag(bag: Path) -> Path:
    """The bag directory, resolved; LaunchError if it exists already or cannot be made."""
    bag = bag.resolve()
    if bag.exists():
        raise LaunchError(f"bag directory exists: {bag}")
    return checked_directory(bag, "record to")


def checked_directory(directory: Path, use: str) -> Path:
    """``directory`` (resolved) if it is a directory or can be made one: not under a file, writable."""
    directory = directory.resolve()
    if directory.exists():
        if not directory.is_dir():
            raise LaunchError(f"cannot {use} {directory}: it is a file, not a directory")
        blocking: Path | None = directory
    else:
        blocking = next((p for p in directory.parents if p.exists()), None)
        if blocking is not None and not blocking.is_dir():
            raise LaunchError(f"cannot {use} {directory}: {blocking} is a file, not a directory")
    if blocking is not None and not os.access(blocking, os.W_OK):
        raise LaunchError(f"cannot {use} {directory}: {blocking} is not writable")
    return directory


def load_path(path_file: Path):
    """The path file's PathSpec; LaunchError for one that cannot be read."""
    try:
        return PathSpec.from_mapping(yaml.safe_load(path_file.read_text()))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, GuidanceError, TypeError, AttributeError) as exc:
        raise LaunchError(f"--path {path_file}: {' '.join(str(exc).split())}") from None


def check_numbers(args: argparse.Namespace) -> None:
    """LaunchError for a non-finite or impossible number among the arguments."""
    if not (args.distance > 0 and math.isfinite(args.distance)):
        raise LaunchError("--distance must be > 0")
    if args.time_limit is not None and not (args.time_limit > 0 and math.isfinite(args.time_limit)):
        raise LaunchError("--time-limit must be > 0")
    if args.duration is not None and not (args.duration > 0 and math.isfinite(args.duration)):
        raise LaunchError("--duration must be > 0 s")
    if args.domain_id is not None and not 0 <= args.domain_id <= MAX_DOMAIN_ID:
        raise LaunchError(f"--domain-id must be 0-{MAX_DOMAIN_ID} (ROS 2 with the default discovery ports), "
                          f"got {args.domain_id}")
    if args.initial_pose is not None and not all(math.isfinite(v) for v in args.initial_pose):
        raise LaunchError("--initial-pose must be three finite numbers")


def make_plan(args: argparse.Namespace, allowed_cpus: set[int]) -> SwimPlan:
    """The plan ``args`` (from :func:`build_parser`) describe; LaunchError (one line) if any is impossible."""
    check_numbers(args)
    params_file = (args.params_file or default_params_file()).resolve()
    if not params_file.is_file():
        raise LaunchError(f"params file not found: {params_file}")
    path = load_path(args.path) if args.path is not None else None
    try:
        mode = args.mode or simulator_mode(params_file)
        scheduling = scheduling_from(args, allowed_cpus, mode)
        overrides = derived_overrides(params_file, args.distance, mode)
        energy_source = monitor_energy_source(params_file)
        period, _ = gait_period(params_file)
        warnings = tuple(unknown_parameters(params_file))
        external = external_controller_topics(params_file)
    except (ValueError, TypeError) as exc:
        raise LaunchError(f"{params_file}: {exc}") from None
    if external is not None and args.composed:
        raise LaunchError("--composed runs the suite's controller in the simulator's process, but hardware_interface "
                          "topic_based takes its commands from a controller outside the swim: drop --composed")
    if external is not None and path is not None:
        raise LaunchError("--path steers the suite's controller, which hardware_interface topic_based does not run")
    overrides["simulator"].append("start_paused:=true")  # released once every listener is matched
    overrides["simulator"].append("allow_reset:=false")  # the summary and the bag describe one run
    if args.initial_pose is not None:
        x, y, yaw = args.initial_pose
        overrides["simulator"].append(f"initial_pose:=[{x!r},{y!r},{math.radians(yaw)!r}]")
    if path is not None:
        overrides["simulator"] = [o for o in overrides["simulator"] if not o.startswith("stop_distance")]
        overrides["simulator"].append("stop_distance:=0.0")  # the path decides when the swim ends
        overrides["guidance"] = [f"path_file:={args.path.resolve()}", "pause_on_complete:=true"]
        if mode == "lockstep":  # the controller waits for each odometry's offset: deterministic, as path_swim
            overrides["controller"].append(f"joint_offset_sync_period:={odometry_period(params_file)!r}")
    bag = None if args.no_bag else checked_bag(args.bag or Path("bags") / time.strftime("swim_%Y%m%d_%H%M%S"))
    custom = custom_data(params_file, args, overrides, mode, energy_source, path) if bag is not None else {}
    # Composed in lockstep, the process records too: its nodes hand their busy topics' bytes to its
    # recorder (topics.RECORDED_IN_PROCESS) and a child process writes the file, so nothing of the loop
    # leaves the process through Fast DDS (the loop waits for nobody in lockstep). In real time a
    # separate recorder keeps the file's writes off the loop's thread.
    records_in_process = args.composed and bag is not None and mode == "lockstep"
    nodes = ([NodeSpec("recorder", tuple(recorder_command(bag, custom)), records=True)]
             if bag is not None and not records_in_process else [])
    if args.composed:
        nodes.append(NodeSpec("composed", tuple(composed_command(params_file, overrides,
                                                                 bag if records_in_process else None)),
                              records=records_in_process))
    else:
        nodes += [NodeSpec(n, tuple(node_command(n, params_file, overrides[n]))) for n in CLOSED_LOOP
                  if not (n == "controller" and external is not None)]
    if path is not None:
        nodes.append(NodeSpec("guidance", tuple(node_command("guidance", params_file, overrides["guidance"]))))
    log_dir = None if args.log_dir is None else checked_directory(args.log_dir, "write logs to")
    return SwimPlan(params_file=params_file, mode=mode, distance=args.distance, duration=args.duration,
                    time_limit=time_limit(args.time_limit, mode, args.duration), composed=args.composed,
                    energy_source=energy_source,
                    gait_period=period, nodes=tuple(nodes), scheduling=scheduling, bag=bag, custom_data=custom,
                    path=path, json=args.json, log_dir=log_dir, plots=not args.no_plots,
                    domain_id=args.domain_id, warnings=warnings, external_controller=external)


def time_limit(given: float | None, mode: str, duration: float | None) -> float:
    """Wall seconds the swim may take. In realtime a duration takes its own length of wall time, so the
    limit follows it (a margin for start-up and the bag); a limit shorter than that is refused before
    anything starts rather than ending the swim early."""
    needed = None if mode != "realtime" or duration is None else 1.1 * duration + REALTIME_MARGIN
    if given is None:
        return max(DEFAULT_TIME_LIMIT, needed or 0.0)
    if needed is not None and given < needed:
        raise LaunchError(f"--time-limit {given:g} s cannot hold a realtime --duration of {duration:g} s (it "
                          f"needs at least {needed:g} s of wall time)")
    return given


def custom_data(params_file: Path, args: argparse.Namespace, overrides: Mapping[str, Sequence[str]], mode: str,
                energy_source: str, path) -> dict[str, str]:
    """What the bag's metadata records about the swim, for the analysis to redo the monitor's sums."""
    common = node_parameters(params_file, "energy_monitor")
    period = next(o.split(":=", 1)[1] for o in overrides["energy_monitor"] if o.startswith("gait_period"))
    custom = {"gait_period": period, "n": str(common.get("n", defaults.N_LINKS)),
              "preset": str(common.get("preset", defaults.PRESET)), "params_file": str(params_file),
              "distance": repr(args.distance), "command_wait": str(monitor_command_wait(mode)),
              "energy_source": energy_source}
    if path is not None:  # the bag analysis draws the path and counts energy per metre of it
        custom.update(path_waypoints=json.dumps([list(p) for p in path.waypoints]), path_file=str(args.path))
    return custom


def default_params_file() -> Path:
    """The package's config/swim.yaml."""
    return config_dir() / "swim.yaml"


def build_parser() -> argparse.ArgumentParser:
    """swim's arguments."""
    parser = argparse.ArgumentParser(
        prog="swim", formatter_class=DefaultsHelpFormatter,
        description="Run the simulator, controller and energy monitor as ROS 2 nodes until the robot has swum "
                    "--distance (or followed --path, or run --duration), recording every topic, then print the "
                    "summary and the bag's analysis.")
    add = parser.add_argument
    add("--params-file", type=Path, default=None, help="ROS params file (default: config/swim.yaml)")
    add("--distance", type=float, default=defaults.DISTANCE, help="m of CM displacement that ends the swim")
    add("--time-limit", type=float, default=None, help=f"s of wall time (default {DEFAULT_TIME_LIMIT:g}; in "
        "realtime with --duration, the duration plus a margin)")
    add("--mode", choices=("lockstep", "realtime"), default=None,
        help="simulator timing mode (default: the params file's, lockstep)")
    add("--duration", type=float, default=None,
        help="s of simulated time after which the swim stops (or at --distance, if sooner)")
    add("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID or a free one)")
    add("--json", action="store_true", help="summary as one JSON object on the last line")
    add("--log-dir", type=Path, default=None, help="write each node's output to DIR/<node>.log")
    add("--bag", type=Path, default=None, help="record every topic to this bag directory "
        "(default: bags/swim_<date>_<time>)")
    add("--no-bag", action="store_true", help="do not record")
    add("--no-plots", action="store_true", help="analyse the bag without drawing its plots (snake-bag analyze "
        "draws them later)")
    add("--composed", action="store_true", help="run the three nodes in one process on one executor, which "
        "in lockstep records the bag too (in realtime the recorder runs beside it): fastest offline; the default "
        "is separate processes, as `ros2 run` starts them")
    add("--path", type=Path, default=None, metavar="FILE.yaml", help="follow this path with the guidance node "
        "(docs/guidance.md); the swim ends when the path is complete (--distance is then not used)")
    add("--initial-pose", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"),
        help="the robot's start: CM position (m) and heading (deg)")
    add("--realtime-priority", type=int, default=None, metavar="P",
        help="run the simulator and controller with SCHED_FIFO priority P (1-98; needs CAP_SYS_NICE)")
    add("--cpus", default=None, metavar="LIST", help="pin the simulator and controller to these CPUs "
        "(e.g. 1 or 0,1 or 0-1)")
    add("--background-nice", type=int, default=BACKGROUND_NICE, metavar="N",
        help="raise the nice value of the recorder and the energy monitor, which only watch the loop, by N "
             "(0-19; 0 leaves them alone): they yield the CPU to the simulator and the controller")
    add("--simulator-cpus", default=None, metavar="LIST",
        help="the simulator alone on these CPUs, every other process on the rest (no privilege needed; "
             "lowers realtime lateness, benchmarks/bench_realtime.py); in realtime on 2 or more CPUs the "
             "default is the last CPU")
    add("--no-pin", action="store_true", help="realtime: leave the simulator to the scheduler like every "
        "other process instead of alone on a CPU")
    return parser
