"""What the launcher knows about a running swim, ROS-free: when to release the simulator, what the
monitor has said, when the swim is over, and its summary. The watcher node only feeds it messages.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass, field

from snake_energy.launch.plan import CLOSED_LOOP, DOMAIN_CHECK_NODE, RECORDER_NODE
from snake_energy.monitor import whole_number
from snake_sim import topics
from snake_sim.cli.json_output import per_cycle
from snake_sim.ros.publisher_lock import UNKNOWN_NODE

MONITOR_CATCH_UP = 60.0  # s after the stop that a lagging energy monitor may take to finish
# s of monitor silence, once its diagnostics say it has reached the loop's last stamp, for the figures it
# published before them to arrive (they come from other publishers of its process)
MONITOR_SETTLE = 0.1
SUMMARY_ENERGY = ("distance", "energy", "cot", "p_avg", "v_bar")  # the monitor's topics the summary reports
# What the recorder must have subscribed before the simulator is released, so the bag holds t = 0.
RECORDED_BEFORE_START = (topics.JOINT_STATES, topics.JOINT_COMMAND, topics.GAINS, topics.REFERENCE,
                         topics.ODOM, topics.APPLIED_WORK, topics.POSE, topics.LINKS, topics.MARKERS,
                         topics.CLOCK, *(topics.energy(k) for k in topics.ENERGY_NAMES))
# What the energy monitor subscribes to, by its energy_source.
MONITOR_INPUTS = {"applied_work": (topics.APPLIED_WORK, topics.ODOM),
                  "joint_states": (topics.JOINT_STATES, topics.JOINT_COMMAND, topics.ODOM)}


def unmatched_by_simulator(expected: Mapping[str, int], simulator_status: Mapping[str, str]) -> list[str]:
    """The topics whose simulator publisher has matched fewer subscriptions than ``expected`` (topic ->
    count seen in this process's graph), by the simulator's diagnostics; all of them before its first."""
    def matched(topic: str) -> int:
        try:
            return int(simulator_status.get(topics.subscribers_key(topic), "-1"))
        except ValueError:
            return -1

    return [t for t, count in expected.items() if matched(t) < count]


def not_listening(subscribers: Callable[[str], set[str]], nodes: Collection[str], recording: bool,
                  energy_source: str, external_controller: tuple[str, str] | None = None) -> list[str]:
    """Who is not subscribed yet among those that must hear t = 0 (empty: all are), as 'node topic'. With
    ``external_controller`` (its commands and states topics) the controller is any node on the states topic
    that is not one of ``nodes`` (a node discovery has not named yet counts once it has a name), and the
    recorder takes its commands instead of the suite controller's topics."""
    missing = []
    recorded = RECORDED_BEFORE_START
    if external_controller is None:
        # Composed, the controller takes each state from the simulator in the process (snake_sim.ros.in_process).
        wanted = [] if "composed" in nodes else [("controller", topics.JOINT_STATES)]
    else:
        commands, states = external_controller
        wanted = []
        if not subscribers(states) - set(nodes) - {LAUNCHER_NODE, UNKNOWN_NODE}:
            missing.append(f"a controller on {states}")
        recorded = (*(t for t in RECORDED_BEFORE_START if t not in CONTROLLER_OUTPUTS), commands, states)
    wanted += [("energy_monitor", t) for t in MONITOR_INPUTS.get(energy_source, (topics.ODOM,))]
    if "guidance" in nodes:
        wanted += [("guidance", topics.ODOM), ("controller", topics.JOINT_OFFSET),
                   ("controller", topics.JOINT_OFFSET_STAMPED)]
    if recording:
        # A composed process that records (no recorder process) takes its nodes' busy topics from them,
        # not through a subscription (topics.RECORDED_IN_PROCESS).
        handed = topics.RECORDED_IN_PROCESS if "composed" in nodes and "recorder" not in nodes else ()
        wanted += [("recorder", t) for t in recorded if t not in handed]
    return missing + [f"{node} {topic}" for node, topic in wanted if node not in subscribers(topic)]


CONTROLLER_OUTPUTS = (topics.JOINT_COMMAND, topics.GAINS, topics.REFERENCE)  # the suite controller's topics
LAUNCHER_NODE = "swim_launcher"


def swim_node_names(processes: Collection[str], recording: bool) -> set[str]:
    """The names of the swim's own nodes (any other node in the graph is an observer, waited for before
    the release): its processes', those inside a composed process (its recorder too), the launcher's and
    the domain check's."""
    return (set(processes) | set(CLOSED_LOOP) | ({RECORDER_NODE} if recording else set())
            | {LAUNCHER_NODE, DOMAIN_CHECK_NODE})


def timing(status: Mapping[str, str]) -> dict[str, float | int | None]:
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
            "physics_us_per_step": 1e6 * physics / steps if steps and physics is not None else None,
            # the imperfections and the timeout action, when on (docs/hil.md)
            **{key: number(key, int) for key in ("states_lost", "commands_lost") if key in status},
            **{key: number(key) for key in ("saturation_time_s", "stop_time_s") if key in status},
            **({"command_timeouts": number("command_timeouts", int)}
               if status.get("mode") == "realtime" and number("command_timeouts", int) else {})}


class Next(enum.Enum):
    """What the watcher does next: go on, pause the simulator, or end the swim."""
    CONTINUE = "continue"
    PAUSE = "pause"  # the swim's end is reached where only the launcher knows it: stop the simulator
    DONE = "done"


@dataclass
class SwimProgress:
    """Follows a swim from the monitor's values, the pose's stamps, diagnostics and guidance status."""

    distance: float
    duration: float | None = None
    follows_path: bool = False
    latest: dict[str, float] = field(default_factory=dict)
    errors: list[str] = field(default_factory=list)
    simulator_status: dict[str, str] = field(default_factory=dict)
    guidance: dict[str, str] = field(default_factory=dict)
    heard_monitor_at: float = 0.0
    ended_at: float | None = None  # when the swim's end was seen
    stopped_at: float | None = None  # when the loop was known to have stopped (its pause answered)
    last_odometry: float | None = None  # the newest /snake/odom stamp, s
    monitor_caught_up: float | None = None  # the newest stamp the monitor has taken both streams to, s

    def on_energy(self, name: str, value: float, now: float) -> None:
        """A figure from the energy monitor (at wall time ``now``)."""
        self.latest[name] = value
        self.heard_monitor_at = now

    def on_sim_time(self, t: float) -> None:
        """The simulation time the newest pose carries, s."""
        self.latest["sim_time"] = t

    def on_status(self, name: str, is_error: bool, message: str, values: Mapping[str, str]) -> None:
        """A node's diagnostics status: errors are kept to report, the monitor's catch-up stamp is noted."""
        line = f"{name}: {message}"
        if is_error and line not in self.errors:
            self.errors.append(line)
        if name == topics.SIMULATOR_STATUS:
            self.simulator_status.update(values)
        elif name == topics.MONITOR_STATUS:
            try:
                self.monitor_caught_up = float(values[topics.MONITOR_CAUGHT_UP])
            except (KeyError, ValueError):
                pass

    def on_odometry(self, t: float) -> None:
        """The stamp of an odometry message, s (the newest one counts)."""
        self.last_odometry = t if self.last_odometry is None else max(t, self.last_odometry)

    def on_paused(self, now: float) -> None:
        """The simulator answered the launcher's pause: it publishes nothing more."""
        if self.stopped_at is None:
            self.stopped_at = now

    def on_guidance(self, values: Mapping[str, str], sim_time: float) -> None:
        """The guidance's status at simulation time ``sim_time``."""
        if self.path_complete:
            return  # the path ended at the first complete status; later ones come from the run-out
        self.guidance.update(values)
        self.guidance["sim_time"] = repr(sim_time)

    @property
    def path_complete(self) -> bool:
        """Whether the guidance said the path is complete."""
        return self.guidance.get("complete") == "True"

    @property
    def sim_time(self) -> float:
        """The newest simulation time heard, s."""
        return self.latest.get("sim_time", 0.0)

    def reached(self) -> bool:
        """Whether the monitor's distance has reached the swim's."""
        return self.latest.get("distance", 0.0) >= self.distance - 1e-9

    def step(self, now: float) -> Next:
        """What the launcher does next, at wall time ``now``."""
        if self.ended_at is None:
            if self.follows_path and self.path_complete:
                self.ended_at = now
                return Next.PAUSE
            if not self.follows_path and self.reached():
                self.ended_at = self.stopped_at = now  # the simulator stops itself at its stop distance
            elif self.duration is not None and self.sim_time >= self.duration:
                self.ended_at = now
                return Next.PAUSE
            return Next.CONTINUE
        # The loop has stopped; a monitor that lags it (niced, on a busy machine) still works through its
        # queue. Its figures are final once its diagnostics say it has reached the last odometry stamp,
        # however long it was silent on the way (at most MONITOR_CATCH_UP).
        if now - self.ended_at > MONITOR_CATCH_UP:
            return Next.DONE
        if self.stopped_at is None or not self.monitor_has_caught_up():
            return Next.CONTINUE
        settled = min(now - self.stopped_at, now - self.heard_monitor_at) > MONITOR_SETTLE
        return Next.DONE if settled else Next.CONTINUE

    def monitor_has_caught_up(self) -> bool:
        """Whether the monitor has taken both its inputs to the loop's last odometry stamp."""
        if self.last_odometry is None:
            return True  # no odometry to wait for
        return self.monitor_caught_up is not None and self.monitor_caught_up >= self.last_odometry - 1e-9

    def where(self) -> str:
        """One progress line."""
        if self.follows_path:
            cross_track = float(self.guidance.get("cross_track_error", "nan"))
            segment = self.guidance.get("segment", "0")
            return f"  t = {self.sim_time:7.2f} s  cross-track {cross_track:+.3f} m, segment {segment}"
        return f"  t = {self.sim_time:7.2f} s  distance = {self.latest.get('distance', 0.0):.3f} m"

    def summary(self, wall: float, path=None) -> dict:
        """The swim's summary: the monitor's figures, the simulated and wall time, the path's."""
        out = {
            "v_bar": self.latest.get("v_bar", math.nan), "p_avg": self.latest.get("p_avg", math.nan),
            "energy": self.latest.get("energy", math.nan), "cot": self.latest.get("cot", math.nan),
            "distance": self.latest.get("distance", 0.0), "sim_time": self.sim_time, "wall_time": wall,
            "real_time_factor": self.sim_time / wall if wall > 0 else math.nan,
            "reached": self.reached(), "timing": timing(self.simulator_status),
        }
        if topics.ENERGY_MEASURED in self.latest:  # the monitor's measured_energy: what the sensors report
            out["energy_measured"] = self.latest[topics.ENERGY_MEASURED]
        if path is not None:
            g = self.guidance
            out.update(reached=self.path_complete, ended="path complete" if self.path_complete else "time limit",
                       path_time=float(g.get("sim_time", "nan")), path_length=path.length,
                       waypoints_reached=whole_number(g.get("waypoints_reached")),
                       cross_track_final=float(g.get("cross_track_error", "nan")),
                       energy_per_meter=out["energy"] / path.length)
        return out


def format_summary(s: Mapping, distance: float) -> str:
    """The swim's summary as the lines swim prints."""
    period = s.get("gait_period")
    if "path_length" in s:
        head = [f"swim: path {'complete' if s['reached'] else 'NOT complete'} ({s['waypoints_reached']} waypoints "
                f"reached, {s['path_length']:.3f} m of path, at t = {s['path_time']:.3f} s)",
                f"  cross-track error:      {s['cross_track_final']:+.4f} m at the end",
                f"  energy per metre:       {s['energy_per_meter']:.4f} J/m of path"]
    else:
        head = []
    nodes = f"three nodes{' in one process' if s.get('composed') else ''}{' and guidance' if head else ''}"
    if s.get("external_controller"):
        nodes = f"simulator and energy monitor, commands on {s['external_controller']}"
    first = (f"  ({nodes}, {s.get('mode', 'lockstep')} through ROS 2 topics)" if head else
             f"swim: {'reached' if s['reached'] else 'did NOT reach'} {distance:g} m ({nodes}, "
             f"{s.get('mode', 'lockstep')} through ROS 2 topics)")
    return "\n".join(head + [
        first,
        f"  forward velocity v_bar: {per_cycle(s['v_bar'], '.4f', 'm/s', period)}  (last complete gait cycle)",
        f"  average power P_avg:    {per_cycle(s['p_avg'], '.4f', 'W', period)}    (last complete gait cycle)",
        f"  energy:                 {s['energy']:.4f} J    (from t = 0, start-up included)",
        *([f"  energy measured:        {s['energy_measured']:.4f} J    (eq. 22 from the published joint states: "
           "what the robot's sensors report)"] if "energy_measured" in s else []),
        f"  cost of transportation: {s['cot']:.5f}",
        f"  distance:               {s['distance']:.4f} m",
        f"  simulated time:         {s['sim_time']:.3f} s",
        f"  wall time:              {s['wall_time']:.2f} s  (real-time factor {s['real_time_factor']:.2f})",
        *timing_lines(s.get("timing") or {}, s.get("mode")),
    ])


def timing_lines(t: Mapping, mode: str | None) -> list[str]:
    """The realtime loop's timing and the bus's losses, when there are any to report."""
    lines = []
    if mode == "realtime" and t.get("lateness_p99_s") is not None:
        lines.append(f"  timing:                 lateness p50 {1e3 * t['lateness_p50_s']:.3f} ms, p99 "
                     f"{1e3 * t['lateness_p99_s']:.3f} ms, {t.get('dropped_periods') or 0} periods dropped")
    if t.get("saturation_time_s") is not None:
        lines.append(f"  torque saturation:      {t['saturation_time_s']:.3f} s at the motors' torque or speed limit")
    if t.get("stop_time_s"):
        lines.append(f"  joint stops:            {t['stop_time_s']:.3f} s with a joint in its stop")
    lost = {k: t[k] for k in ("states_lost", "commands_lost", "command_timeouts") if t.get(k)}
    if lost:
        lines.append("  bus:                    " + ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in lost.items()))
    return lines
