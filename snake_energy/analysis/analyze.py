"""``snake-bag analyze BAG``: a recorded swim's v_bar, P_avg, energy, COT and distance, without a ROS runtime.

Reads the bag in one pass with the project's reader (every CRC checked, chunk by chunk) and decodes
only the topics it needs with rosbags (strict CDR checks; Jazzy's types, else the schema in the bag):
/joint_states, /joint_command, /snake/applied_work and /snake/odom (the energy source the live monitor
used, from custom_data) go through the same :class:`~snake_energy.monitor.EnergyBook` the energy
monitor uses; the result is compared with the monitor's recorded /snake/energy/* values. Other topics
(service events included) are not decoded. Memory is bounded by the plot resolution, not the run's
length. Prints a summary (``--json``: one JSON object on the last line), writes PNG plots, with
``--csv`` one CSV per topic, with ``--animate FILE.gif|FILE.mp4`` an animation of the swim.
"""

from __future__ import annotations

import argparse
import csv
import heapq
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from snake_energy.monitor import COMMAND_WAIT, EnergyBook, GuidanceTrack
from snake_sim import defaults
from snake_sim import topics as names
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.cli.json_output import json_safe, per_cycle
from snake_sim.ros import cdr
from snake_sim.stamps import stamp_ns, stamp_seconds

ENERGY_TOPICS = ("p_avg", "v_bar", "energy", "cot", "distance")
MIN_GAIT_PERIOD, MAX_GAIT_PERIOD = 1e-3, 3600.0  # s: shorter than a control period or an hour is no gait
STAMP_ORDER = {names.JOINT_STATES: 0, names.JOINT_COMMAND: 1, names.APPLIED_WORK: 2, names.ODOM: 3}
JOINT_STATE_TOPICS = (names.JOINT_STATES, names.JOINT_COMMAND, names.APPLIED_WORK)  # sensor_msgs/JointState
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
REORDER_WINDOW = 20_000  # messages held to put the energy topics in stamp order (5 s at 1 kHz)
MAX_PLOT_POINTS = 20_000  # per plotted series
VALIDITY_BLOCK = 4096  # states per block of the joint-limit and crossing scan
LONG_BAG_BYTES = 20_000_000  # larger bags show a progress bar
ANIMATION_FRAMES = 200  # robot outlines in an animation (10 s at ANIMATION_FPS)
ANIMATION_FPS = 20


class AnalysisError(RuntimeError):
    """An expected failure (not a bag, unreadable, missing topics): reported without a traceback."""


@dataclass
class Series:
    t: list[float] = field(default_factory=list)
    rows: list[np.ndarray] = field(default_factory=list)

    def add(self, t: float, values) -> None:
        self.t.append(t)
        self.rows.append(np.asarray(values, float))

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.t), np.asarray(self.rows)


def _flatten(prefix: str, value, out: dict) -> None:
    if hasattr(value, "__dataclass_fields__"):
        for name in value.__dataclass_fields__:
            if name.startswith("__"):
                continue  # rosbags' type tag
            _flatten(f"{prefix}.{name}" if prefix else name, getattr(value, name), out)
    elif isinstance(value, np.ndarray):
        for i, v in enumerate(value.tolist()):
            out[f"{prefix}[{i}]"] = v
    elif isinstance(value, list | tuple):
        if all(isinstance(v, str | int | float) for v in value):
            for i, v in enumerate(value):
                out[f"{prefix}[{i}]"] = v
        else:
            out[f"{prefix}.count"] = len(value)  # arrays of messages: too wide for a table
    elif isinstance(value, str | int | float | bool):
        out[prefix] = value


def open_bag(bag: Path):
    """The bag opened with the project's reader (streams chunk by chunk, checks every CRC)."""
    from snake_sim.bag.errors import BagError
    from snake_sim.bag.reader import BagReader

    try:
        return BagReader(bag).open()
    except BagError as exc:
        raise AnalysisError(str(exc)) from None


class Decoder:
    """CDR bytes -> rosbags message objects, for the topics asked for: the types rosbags knows for Jazzy,
    else the schema the bag itself holds (ros2msg). A topic whose type cannot be resolved either way
    raises AnalysisError when it is needed and is skipped (one warning) when it is not."""

    def __init__(self, topics: dict, names_expected: dict[str, tuple[str, ...]] | None = None) -> None:
        """``names_expected``: per JointState topic, the names its messages usually carry (read faster)."""
        from rosbags.typesys import Stores, get_typestore

        self.store = get_typestore(Stores.ROS2_JAZZY)
        self.topics = topics
        self.types: dict[str, str | None] = {}
        self.joint_decoders: dict[str, cdr.JointStateDecoder] = {}
        self.names_expected = names_expected or {}

    def type_of(self, topic: str) -> str | None:
        if topic not in self.types:
            self.types[topic] = self._resolve(self.topics[topic])
        return self.types[topic]

    def _resolve(self, topic) -> str | None:
        from rosbags.typesys import get_types_from_msg

        if topic.type in self.store.types:
            return topic.type
        if topic.schema_encoding == "ros2msg" and topic.definition and "/msg/" in topic.type:
            try:
                self.store.register(get_types_from_msg(topic.definition.decode(), topic.type))
                return topic.type
            except Exception:  # noqa: BLE001 - rosbags' parser raises its own and generic types
                return None
        return None

    def joint_state(self, topic: str, data: bytes) -> cdr.JointStateData:
        """A sensor_msgs/JointState topic's message: read by snake_sim.ros.cdr, as the live monitor reads it
        (the same floats as rosbags', several times faster); rosbags' reading for CDR it does not take."""
        if self.topics[topic].type == JOINT_STATE_TYPE:
            decoder = self.joint_decoders.get(topic)
            if decoder is None:
                decoder = self.joint_decoders[topic] = cdr.JointStateDecoder(self.names_expected.get(topic, ()))
            try:
                return decoder(data)
            except cdr.CdrError:
                pass  # a layout the fast reader refuses (big-endian CDR, say): rosbags decides
        msg = self.decode(topic, data)
        try:
            return cdr.JointStateData(stamp_ns(msg.header.stamp), msg.header.frame_id, tuple(msg.name),
                                      *(np.asarray(getattr(msg, f), float) for f in ("position", "velocity", "effort")))
        except AttributeError:
            raise AnalysisError(f"{topic}: {self.topics[topic].type} is not a sensor_msgs/JointState") from None

    def decode(self, topic: str, data: bytes):
        msgtype = self.type_of(topic)
        if msgtype is None:
            raise AnalysisError(f"{topic}: its type {self.topics[topic].type or '(none)'} cannot be decoded "
                                "(not a Jazzy type and no usable schema in the bag)")
        try:
            return self.store.deserialize_cdr(data, msgtype)
        except Exception as exc:  # noqa: BLE001 - any decoding failure is the bag's, not ours
            raise AnalysisError(f"{topic}: message cannot be decoded as {msgtype}: {exc}") from None


class Decimated:
    """Every ``step``-th sample of a series: plots need a few thousand points, not every period."""

    def __init__(self, expected: int, max_points: int = MAX_PLOT_POINTS) -> None:
        self.step = max(1, -(-int(expected) // max_points))
        self.series = Series()
        self.seen = 0

    def add(self, t: float, values) -> None:
        if self.seen % self.step == 0:
            self.series.add(t, values)
        self.seen += 1


class ValidityScan:
    """The largest joint angle and the first time links cross, over every state, in blocks."""

    def __init__(self, robot) -> None:
        self.robot = robot
        self.t: list[float] = []
        self.phi: list = []
        self.max_angle = 0.0
        self.cross_at: float | None = None
        self.count = 0

    def add(self, t: float, phi) -> None:
        self.t.append(t)
        self.phi.append(phi)
        if len(self.t) >= VALIDITY_BLOCK:
            self.flush()

    def flush(self) -> None:
        if not self.t:
            return
        block = validity(self.robot, np.asarray(self.t), np.asarray(self.phi, float))
        self.count += len(self.t)
        self.max_angle = max(self.max_angle, block["max_joint_angle_deg"])
        if self.cross_at is None:
            self.cross_at = block["links_cross_at"]
        self.t, self.phi = [], []

    def result(self) -> dict:
        self.flush()
        return {"max_joint_angle_deg": self.max_angle if self.count else math.nan, "links_cross_at": self.cross_at}


class CsvTables:
    """``--csv``: one CSV per topic, fields flattened; topics that cannot be decoded are skipped."""

    def __init__(self, out: Path, decoder: Decoder) -> None:
        self.out, self.decoder = out, decoder
        self.writers: dict[str, tuple] = {}
        self.skipped: set[str] = set()

    def add(self, topic: str, log_time: int, data: bytes, msg=None) -> None:
        if topic in self.skipped:
            return
        if msg is None:
            if self.decoder.type_of(topic) is None:
                self.skipped.add(topic)
                print(f"snake-bag analyze: {topic}: type {self.decoder.topics[topic].type} cannot be decoded; "
                      "no CSV for it", file=sys.stderr)
                return
            msg = self.decoder.decode(topic, data)
        row: dict = {"log_time_ns": log_time}
        _flatten("", msg, row)
        if topic not in self.writers:
            f = (self.out / (topic.strip("/").replace("/", "__") + ".csv")).open("w", newline="")
            w = csv.DictWriter(f, fieldnames=list(row), extrasaction="ignore")
            w.writeheader()
            self.writers[topic] = (f, w)
        self.writers[topic][1].writerow(row)

    def close(self) -> None:
        for f, _ in self.writers.values():
            f.close()


def analyze(bag: Path, gait_period: float | None, preset: str | None, n: int | None,
            csv_dir: Path | None = None, frames: int = 0, show_progress: bool = False) -> tuple[dict, dict]:
    """Summary and the series used by the plots (``frames``: robot outlines kept for an animation).

    One pass over the bag, in bounded memory: the messages the energy book needs go through a
    reorder window (stamp order, each state before the command answering it), the plotted series are
    decimated from the bag's message counts, and the validity scan works in blocks."""
    from snake_sim.bag.errors import BagError
    from snake_sim.cli.progress import progress
    from snake_sim.robot.params import ParameterError, load_preset
    from snake_sim.robot.robot_description import joint_names

    reader = open_bag(bag)
    topics = reader.topics
    if names.JOINT_STATES not in topics:  # before asking for anything else: nothing to analyse at all
        raise AnalysisError(f"{bag} has no /joint_states (topics: {', '.join(sorted(topics)) or 'none'})")
    extra = reader.custom_data
    if gait_period is not None and not (math.isfinite(gait_period)
                                        and MIN_GAIT_PERIOD <= gait_period <= MAX_GAIT_PERIOD):
        raise AnalysisError(f"--gait-period must be {MIN_GAIT_PERIOD:g} to {MAX_GAIT_PERIOD:g} s, got {gait_period}")
    try:
        recorded_period = float(extra.get("gait_period", 0) or 0)
        recorded_n = int(extra["n"]) if "n" in extra else None
    except ValueError as exc:
        raise AnalysisError(f"bad custom_data gait_period or n: {exc}") from None
    period = gait_period or recorded_period
    if not period > 0:
        raise AnalysisError("the gait period is unknown: the bag has no custom_data gait_period; give --gait-period")
    if n is not None and recorded_n is not None and n != recorded_n:
        raise AnalysisError(f"--n {n} contradicts the bag, recorded with n = {recorded_n} (its COT would be off "
                            f"by {recorded_n / n:g}x)")
    n = n or recorded_n or defaults.N_LINKS
    try:
        robot = load_preset(preset or extra.get("preset", defaults.PRESET), n=n)
    except ParameterError as exc:
        raise AnalysisError(str(exc)) from None
    try:  # the live monitor's wait for commands (-1: until each arrives), so that both give the same numbers
        command_wait = int(extra.get("command_wait", COMMAND_WAIT))
        book = EnergyBook(robot.total_mass, period, command_wait=None if command_wait == -1 else command_wait,
                          energy_source=str(extra.get("energy_source", "joint_states")))
    except ValueError as exc:
        raise AnalysisError(f"bad custom_data command_wait or energy_source: {exc}") from None
    if book.energy_source == "applied_work" and names.APPLIED_WORK not in topics:
        raise AnalysisError(f"{bag}: its monitor counted /snake/applied_work, which was not recorded")
    joints = tuple(joint_names(n))
    decoder = Decoder(topics, {names.JOINT_STATES: joints, names.JOINT_COMMAND: joints,
                               names.APPLIED_WORK: (names.APPLIED_WORK_NAME,)})
    count = {name: t.message_count for name, t in topics.items()}
    states = count[names.JOINT_STATES]
    series = {"phi": Decimated(states), "power": Decimated(states), "energy": Decimated(states),
              "p_avg": Decimated(states), "phi_ref": Decimated(count.get(names.REFERENCE, 0)),
              "odom": Decimated(count.get(names.ODOM, 0)), "v": Decimated(count.get(names.ODOM, 0))}
    scan = ValidityScan(robot)
    links_total = count.get(names.LINKS, 0)
    keep_links = set(np.linspace(0, links_total - 1, min(links_total, max(6, frames))).astype(int).tolist()
                     if links_total else [])
    links: list[tuple[float, np.ndarray]] = []
    links_seen = 0
    monitor_raw: dict[str, tuple[str, bytes]] = {}
    tables = CsvTables(csv_dir, decoder) if csv_dir is not None else None
    window: list[tuple] = []
    last_key: tuple | None = None
    sequence = 0
    first_t: float | None = None
    last_t = 0.0

    def consume(topic: str, msg, stamp: int) -> None:
        nonlocal first_t, last_t
        t = stamp_seconds(stamp)
        if topic == names.JOINT_STATES:
            full = len(msg.velocity) and len(msg.effort)
            if full and book.add_joint_sample(t, msg.effort, msg.velocity):
                first_t = t if first_t is None else first_t
                last_t = t
                scan.add(t, msg.position)
                series["phi"].add(t, msg.position)
                series["power"].add(t, [book.power])
                series["energy"].add(t, [book.energy])
                series["p_avg"].add(t, [book.p_avg])
        elif topic == names.JOINT_COMMAND and len(msg.effort):
            book.add_command(t, msg.effort)
        elif topic == names.APPLIED_WORK and len(msg.position) == 1 and len(msg.velocity) == 1:
            book.add_applied_work(t, float(msg.position[0]), float(msg.velocity[0]))
        elif topic == names.ODOM:
            p = msg.pose.pose.position
            if book.add_pose_sample(t, p.x, p.y, msg.twist.twist.linear.x):
                series["odom"].add(t, [p.x, p.y])
                series["v"].add(t, [msg.twist.twist.linear.x])

    def release(key: tuple, topic: str, msg) -> None:
        nonlocal last_key
        if last_key is not None and key < last_key:
            raise AnalysisError(f"{topic} at t = {stamp_seconds(key[0]):.6f} s arrives more than "
                                f"{REORDER_WINDOW} messages out of stamp order; the bag cannot be analysed in one pass")
        last_key = key
        consume(topic, msg, key[0])

    guidance = GuidanceTrack()
    cross_track = Decimated(count.get(names.GUIDANCE, 0))
    needed = set(STAMP_ORDER) | {names.REFERENCE, names.LINKS, names.GUIDANCE}
    needed |= {names.energy(k) for k in ENERGY_TOPICS}
    wanted = None if tables is not None else [t for t in topics if t in needed]
    total_bytes = sum(f.stat().st_size for f in reader.files)
    try:
        with progress(sum(count[t] for t in (wanted or topics)) if count else None, "analyze", unit="msg",
                      enabled=show_progress and total_bytes > LONG_BAG_BYTES, unit_scale=True) as bar:
            for m in reader.messages(topics=wanted):
                bar.update()
                topic = m.topic
                msg = None
                if topic in STAMP_ORDER:
                    if topic in JOINT_STATE_TOPICS:
                        msg = decoder.joint_state(topic, m.data)
                        stamp = msg.stamp_ns
                    else:
                        msg = decoder.decode(topic, m.data)
                        stamp = stamp_ns(msg.header.stamp)
                    # In stamp order, each state before the command answering it: the order the live
                    # monitor sees in lockstep, whatever order the recorder received them in.
                    key = (stamp, STAMP_ORDER[topic], sequence)
                    sequence += 1
                    heapq.heappush(window, (key, topic, msg))
                    if len(window) > REORDER_WINDOW:
                        release(*heapq.heappop(window))
                elif topic == names.REFERENCE:
                    msg = decoder.decode(topic, m.data)
                    series["phi_ref"].add(stamp_seconds(msg.header.stamp), msg.position)
                elif topic == names.LINKS:
                    if links_seen in keep_links:
                        msg = decoder.decode(topic, m.data)
                        links.append((stamp_seconds(msg.header.stamp),
                                      np.array([[q.position.x, q.position.y] for q in msg.poses])))
                    links_seen += 1
                elif topic.startswith(names.ENERGY_PREFIX + "/") and topic.rsplit("/", 1)[1] in ENERGY_TOPICS:
                    monitor_raw[topic.rsplit("/", 1)[1]] = (topic, m.data)  # only the last one counts
                elif topic == names.GUIDANCE:
                    msg = decoder.decode(topic, m.data)
                    values = {kv.key: kv.value for st in msg.status for kv in st.values}
                    guidance.add(stamp_seconds(msg.header.stamp), values)
                    if "cross_track_error" in values:
                        cross_track.add(stamp_seconds(msg.header.stamp), [float(values["cross_track_error"])])
                if tables is not None:  # rosbags' message objects, flattened field by field
                    tables.add(topic, m.log_time, m.data, None if topic in JOINT_STATE_TOPICS else msg)
            while window:
                release(*heapq.heappop(window))
    except BagError as exc:
        raise AnalysisError(str(exc)) from None
    finally:
        reader.close()
        if tables is not None:
            tables.close()
    if first_t is None:
        raise AnalysisError(f"{names.JOINT_STATES} carries no velocity and effort: nothing to integrate")
    monitor = {k: float(decoder.decode(topic, data).data) for k, (topic, data) in monitor_raw.items()}
    summary = {"v_bar": book.v_bar, "p_avg": book.p_avg, "energy": book.energy, "cot": book.cot,
               "distance": book.distance, "sim_time": last_t - first_t,
               "gait_period": period, "cycles": len(book.energy_integral.completed),
               "first_stamp": book.first_stamp, **scan.result()}
    summary.update({f"monitor_{k}": monitor.get(k, math.nan) for k in ENERGY_TOPICS})
    summary["tracking_rms_deg"] = tracking_rms_deg(series["phi"].series, series["phi_ref"].series, period)
    waypoints = None
    if guidance.samples:
        try:
            waypoints = json.loads(extra.get("path_waypoints", "null"))
        except ValueError:
            waypoints = None
        length = (float(np.hypot(*np.diff(np.asarray(waypoints, float), axis=0).T).sum()) if waypoints
                  else guidance.path_length)
        summary.update(guidance.summary(), path_length=length, energy_per_meter=book.energy / length)
    return summary, {"series": {k: v.series for k, v in series.items()}, "links": links, "robot": robot,
                     "guidance": cross_track.series, "waypoints": waypoints}


def tracking_rms_deg(phi, phi_ref, period: float) -> float:
    """RMS over joints and time of phi - phi* (deg) after the first gait cycle: the published joint
    angles (what the sensors report) against the controller's references, at the references' stamps."""
    t, angles = phi.arrays()
    tr, ref = phi_ref.arrays()
    keep = tr >= tr[0] + period if len(tr) else tr
    if len(t) < 2 or not np.any(keep) or angles.shape[1] != ref.shape[1]:
        return math.nan
    tr, ref = tr[keep], ref[keep]
    at = np.column_stack([np.interp(tr, t, angles[:, j]) for j in range(angles.shape[1])])
    return math.degrees(float(np.sqrt(np.mean((at - ref) ** 2))))


def validity(robot, t: np.ndarray, phi: np.ndarray) -> dict:
    """The largest joint angle and when links first crossed (None: never), from the joint angles alone."""
    from snake_sim.physics.model import SnakeModel
    from snake_sim.robot.geometry import body_states, first_crossing
    from snake_sim.robot.params import load_preset

    if phi.ndim != 2 or not phi.size:
        return {"max_joint_angle_deg": math.nan, "links_cross_at": None}
    if phi.shape[1] != robot.n - 1:  # the shape alone decides: any robot with that many equal links
        robot = load_preset(defaults.PRESET, n=phi.shape[1] + 1)
    k = first_crossing(model := SnakeModel(robot), body_states(model, phi))
    return {"max_joint_angle_deg": math.degrees(float(np.max(np.abs(phi)))),
            "links_cross_at": None if k is None else float(t[k])}


def plot(data: dict, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = data["series"]
    written = []
    t, phi = s["phi"].arrays()
    fig, ax = plt.subplots(figsize=(9, 4))
    joints = range(0, phi.shape[1], max(1, phi.shape[1] // 3))
    tr, ref = s["phi_ref"].arrays()
    for j in joints:
        (line,) = ax.plot(t, np.degrees(phi[:, j]), label=f"joint {j + 1}")
        if len(tr):
            ax.plot(tr, np.degrees(ref[:, j]), "--", color=line.get_color(), label=f"joint {j + 1} reference")
    ax.set(xlabel="t [s]", ylabel="phi [deg]", title="Joint angles and references")
    ax.legend(fontsize=7, ncol=2)
    written.append(_save(fig, out / "joint_angles.png"))

    fig, ax = plt.subplots(figsize=(7, 5))
    to, xy = s["odom"].arrays()
    if len(to):
        ax.plot(xy[:, 0], xy[:, 1], "k-", lw=1, label="CM path")
    links = data["links"]
    for k in np.linspace(0, len(links) - 1, min(6, len(links))).astype(int) if links else []:
        tl, pts = links[k]
        ax.plot(pts[:, 0], pts[:, 1], "o-", ms=3, label=f"robot at t = {tl:.1f} s")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Centre-of-mass path", aspect="equal")
    ax.legend(fontsize=7)
    written.append(_save(fig, out / "path.png"))

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    tp, power = s["power"].arrays()
    te, energy = s["energy"].arrays()
    a1.plot(tp, power[:, 0], lw=0.6)
    a1.set(ylabel="joint power [W]", title="Instantaneous power and cumulative energy")
    a2.plot(te, energy[:, 0])
    a2.set(xlabel="t [s]", ylabel="energy [J]")
    written.append(_save(fig, out / "power_energy.png"))

    if data.get("guidance") is not None and data["guidance"].t:
        written.append(plot_path_following(data, out))

    fig, ax = plt.subplots(figsize=(9, 3.5))
    tv, v = s["v"].arrays()
    if len(tv):
        ax.plot(tv, v[:, 0])
    ax.set(xlabel="t [s]", ylabel="forward velocity [m/s]", title="Forward velocity (eq. 3)")
    written.append(_save(fig, out / "forward_velocity.png"))
    return written


def plot_path_following(data: dict, out: Path) -> Path:
    """The CM path against the waypoints, and the cross-track error over time (a --path swim)."""
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    to, xy = data["series"]["odom"].arrays()
    if data.get("waypoints"):
        w = np.asarray(data["waypoints"], float)
        a1.plot(w[:, 0], w[:, 1], "k--", lw=1, label="path")
        a1.plot(w[:, 0], w[:, 1], "ks", ms=5)
    if len(to):
        a1.plot(xy[:, 0], xy[:, 1], "-", color="tab:blue", label="CM")
    a1.set(xlabel="x [m]", ylabel="y [m]", title="Path following", aspect="equal")
    a1.legend(fontsize=7)
    tg, y = data["guidance"].arrays()
    a2.plot(tg, y[:, 0])
    a2.axhline(0.0, color="k", lw=0.5)
    a2.set(xlabel="t [s]", ylabel="cross-track error [m]", title="Cross-track error")
    return _save(fig, out / "path_following.png")


def animate(data: dict, path: Path, fps: int = ANIMATION_FPS) -> Path:
    """The swim as a GIF (Pillow) or MP4 (ffmpeg from imageio-ffmpeg): the links at each kept instant,
    the CM path so far, time and the running P_avg in the frame."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    suffix = path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise AnalysisError(f"--animate {path}: give a .gif or .mp4 file")
    links = data["links"]
    if len(links) < 2:
        raise AnalysisError("the bag has no /snake/links to animate (record it, as swim does)")
    s = data["series"]
    to, xy = s["odom"].arrays()
    tp, p_avg = s["p_avg"].arrays()
    pts = np.concatenate([p for _, p in links] + ([xy] if len(to) else []))
    margin = 0.1 * max(np.ptp(pts[:, 0]), np.ptp(pts[:, 1]), 0.1)
    fig, ax = plt.subplots(figsize=(7, 5))
    ax.set(xlim=(pts[:, 0].min() - margin, pts[:, 0].max() + margin),
           ylim=(pts[:, 1].min() - margin, pts[:, 1].max() + margin), xlabel="x [m]", ylabel="y [m]",
           aspect="equal", title="Swim")
    (path_line,) = ax.plot([], [], "k-", lw=1, label="CM path")
    (body,) = ax.plot([], [], "o-", ms=3, color="tab:blue", label="links")
    label = ax.text(0.02, 0.96, "", transform=ax.transAxes, va="top", family="monospace")
    ax.legend(loc="lower right", fontsize=7)

    def frame(k: int):
        t, joints = links[k]
        body.set_data(joints[:, 0], joints[:, 1])
        shown = to <= t
        path_line.set_data(xy[shown, 0], xy[shown, 1]) if len(to) else None
        power = float(np.interp(t, tp, p_avg[:, 0])) if len(tp) else math.nan
        label.set_text(f"t = {t:7.2f} s\nP_avg = {per_cycle(power, '.4g', 'W', None)}")
        return body, path_line, label

    movie = animation.FuncAnimation(fig, frame, frames=len(links), blit=True)
    writer: animation.AbstractMovieWriter
    if suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    else:
        import imageio_ffmpeg

        matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        writer = animation.FFMpegWriter(fps=fps, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        movie.save(str(path), writer=writer, dpi=90)
    except (OSError, RuntimeError, ValueError) as exc:
        raise AnalysisError(f"cannot write {path}: {exc}") from None
    finally:
        plt.close(fig)
    return path


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def is_number(value) -> bool:
    """A finite figure (a summary that went through JSON holds None for one it could not compute)."""
    return value is not None and math.isfinite(value)


def format_summary(s: dict) -> str:
    def row(label: str, key: str, unit: str) -> str:
        mine, theirs = (math.nan if s.get(k) is None else s[k] for k in (key, f"monitor_{key}"))
        if not math.isfinite(mine) and key in ("v_bar", "p_avg"):
            return f"  {label:24s} {per_cycle(mine, '', unit, s.get('gait_period'))}"
        rel = abs(mine - theirs) / abs(theirs) if math.isfinite(theirs) and theirs else math.nan
        return f"  {label:24s} {mine:12.6g} {unit:5s} (energy monitor {theirs:.6g}, rel. diff {rel:.1e})"

    late = s.get("first_stamp") or 0.0
    return "\n".join([f"bag analysis ({s['cycles']} gait cycles of {s['gait_period']:.4f} s, "
                      f"{s['sim_time']:.3f} s of joint states"
                      + (f"; recording started at t = {late:.3f} s: energy and COT count from there)" if late else ")"),
                      row("forward velocity v_bar", "v_bar", "m/s"), row("average power P_avg", "p_avg", "W"),
                      row("energy", "energy", "J"), row("cost of transportation", "cot", ""),
                      row("distance", "distance", "m"),
                      *([f"  path following           {s['waypoints_reached']} waypoints reached"
                         f"{' (complete)' if s.get('path_complete') else ''}, cross-track "
                         f"{s['cross_track_final']:+.4f} m at the end, RMS {s['cross_track_rms']:.4f} m "
                         "after settling, "
                         f"{s['energy_per_meter']:.4g} J per metre of path"]
                        if "cross_track_final" in s else []),
                      *([f"  joint tracking error     {s['tracking_rms_deg']:12.6g} deg   (RMS of phi - phi* after the "
                         "first gait cycle)"] if is_number(s.get("tracking_rms_deg")) else []),
                      f"  largest joint angle      {s['max_joint_angle_deg']:12.6g} deg"
                      + ("" if s.get("links_cross_at") is None else
                         f"  (WARNING: links cross from t = {s['links_cross_at']:.3f} s; the model has no contact)")])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snake-bag analyze", formatter_class=DefaultsHelpFormatter,
                                     description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="directory for plots and CSVs (default BAG/analysis)")
    parser.add_argument("--csv", action="store_true", help="also write one CSV per topic")
    parser.add_argument("--json", action="store_true", help="summary as one JSON object on the last line")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--gait-period", type=float, default=None, help="s (default: from the bag's custom_data)")
    parser.add_argument("--preset", default=None, help="robot preset (default: from the bag, else paper)")
    parser.add_argument("--n", type=int, default=None, help="number of links (default: from the bag, else 10)")
    parser.add_argument("--animate", type=Path, default=None, metavar="FILE.gif|FILE.mp4",
                        help="an animation of the swim (links, CM path, time and running P_avg)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on long bags")
    args = parser.parse_args(argv)
    bag = args.bag.resolve()
    out = args.out or ((bag if bag.is_dir() else bag.parent) / "analysis")
    try:
        if args.animate is not None and args.animate.suffix.lower() not in (".gif", ".mp4"):
            raise AnalysisError(f"--animate {args.animate}: give a .gif or .mp4 file")
        open_bag(bag).close()  # no output directory for something that is not a bag
        if args.csv or not args.no_plots:
            try:
                out.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise AnalysisError(f"cannot write to {out}: {exc.strerror or exc}") from None
        summary, data = analyze(bag, args.gait_period, args.preset, args.n, out if args.csv else None,
                                frames=ANIMATION_FRAMES if args.animate else 0, show_progress=not args.no_progress)
        plots = [] if args.no_plots else plot(data, out)
        if args.animate is not None:
            summary["animation"] = str(animate(data, args.animate))
    except AnalysisError as exc:
        print(f"snake-bag analyze: {exc}", file=sys.stderr)
        return 2
    summary["plots"] = [str(p) for p in plots]
    if args.json:
        print(json.dumps(json_safe(summary)))
    else:
        print(format_summary(summary))
        if plots:
            print(f"  plots: {out}")
        if "animation" in summary:
            print(f"  animation: {summary['animation']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
