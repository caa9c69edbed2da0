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
import heapq
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from snake_energy.analysis.reading import AnalysisError, CsvTables, Decimated, Decoder, ValidityScan, open_bag
from snake_energy.monitor import COMMAND_WAIT, EnergyBook, GuidanceTrack
from snake_sim import defaults
from snake_sim import topics as names
from snake_sim.bag.errors import BagError
from snake_sim.bag.reader import BagReader
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.cli.json_output import json_safe, per_cycle
from snake_sim.cli.progress import progress
from snake_sim.robot.params import ParameterError, RobotParams, load_preset
from snake_sim.robot.robot_description import joint_names
from snake_sim.stamps import stamp_ns, stamp_seconds

__all__ = ["AnalysisError", "Decoder", "analyze", "format_summary", "main"]
ENERGY_TOPICS = ("p_avg", "v_bar", "energy", "cot", "distance")
MIN_GAIT_PERIOD, MAX_GAIT_PERIOD = 1e-3, 3600.0  # s: shorter than a control period or an hour is no gait
STAMP_ORDER = {names.JOINT_STATES: 0, names.JOINT_COMMAND: 1, names.APPLIED_WORK: 2, names.ODOM: 3}
JOINT_STATE_TOPICS = (names.JOINT_STATES, names.JOINT_COMMAND, names.APPLIED_WORK)  # sensor_msgs/JointState
REORDER_WINDOW = 20_000  # messages held to put the energy topics in stamp order (5 s at 1 kHz)
LONG_BAG_BYTES = 20_000_000  # larger bags show a progress bar


def analyze(bag: Path, gait_period: float | None, preset: str | None, n: int | None,
            csv_dir: Path | None = None, frames: int = 0, show_progress: bool = False) -> tuple[dict, dict]:
    """Summary and the series used by the plots (``frames``: robot outlines kept for an animation).

    One pass over the bag, in bounded memory: the messages the energy book needs go through a
    reorder window (stamp order, each state before the command answering it), the plotted series are
    decimated from the bag's message counts, and the validity scan works in blocks."""
    reader = open_bag(bag)
    if names.JOINT_STATES not in reader.topics:  # before asking for anything else: nothing to analyse at all
        raise AnalysisError(f"{bag} has no /joint_states (topics: {', '.join(sorted(reader.topics)) or 'none'})")
    try:
        period, robot, book = energy_book(bag, reader, gait_period, preset, n)
        bag_pass = BagPass(reader, book, robot, csv_dir, frames)
        bag_pass.run(show_progress)
    except BagError as exc:
        raise AnalysisError(str(exc)) from None
    finally:
        reader.close()
    return bag_pass.result(period, reader.custom_data)


def energy_book(bag: Path, reader: BagReader, gait_period: float | None, preset: str | None,
                n: int | None) -> tuple[float, RobotParams, EnergyBook]:
    """The gait period, the robot and an energy book set up as the live monitor was (custom_data), the
    arguments overriding the bag where given; AnalysisError for what contradicts or cannot be read."""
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
    try:
        robot = load_preset(preset or extra.get("preset", defaults.PRESET), n=n or recorded_n or defaults.N_LINKS)
    except ParameterError as exc:
        raise AnalysisError(str(exc)) from None
    try:  # the live monitor's wait for commands (-1: until each arrives), so that both give the same numbers
        command_wait = int(extra.get("command_wait", COMMAND_WAIT))
        book = EnergyBook(robot.total_mass, period, command_wait=None if command_wait == -1 else command_wait,
                          energy_source=str(extra.get("energy_source", "joint_states")))
    except ValueError as exc:
        raise AnalysisError(f"bad custom_data command_wait or energy_source: {exc}") from None
    if book.energy_source == "applied_work" and names.APPLIED_WORK not in reader.topics:
        raise AnalysisError(f"{bag}: its monitor counted /snake/applied_work, which was not recorded")
    return period, robot, book


class BagPass:
    """One pass over a bag's messages: the energy book's inputs in stamp order, the plotted series, the
    robot outlines for an animation, the monitor's recorded figures, the guidance's track."""

    def __init__(self, reader: BagReader, book: EnergyBook, robot: RobotParams, csv_dir: Path | None,
                 frames: int) -> None:
        topics = reader.topics
        joints = tuple(joint_names(robot.n))
        self.reader, self.book, self.robot = reader, book, robot
        self.decoder = Decoder(topics, {names.JOINT_STATES: joints, names.JOINT_COMMAND: joints,
                                        names.APPLIED_WORK: (names.APPLIED_WORK_NAME,)})
        self.count = {name: t.message_count for name, t in topics.items()}
        states, odom = self.count[names.JOINT_STATES], self.count.get(names.ODOM, 0)
        self.series = {"phi": Decimated(states), "power": Decimated(states), "energy": Decimated(states),
                       "p_avg": Decimated(states), "phi_ref": Decimated(self.count.get(names.REFERENCE, 0)),
                       "odom": Decimated(odom), "v": Decimated(odom)}
        self.scan = ValidityScan(robot)
        links_total = self.count.get(names.LINKS, 0)
        self.keep_links = set(np.linspace(0, links_total - 1, min(links_total, max(6, frames))).astype(int).tolist()
                              if links_total else [])
        self.links: list[tuple[float, np.ndarray]] = []
        self.links_seen = 0
        self.monitor_raw: dict[str, tuple[str, bytes]] = {}
        self.tables = CsvTables(csv_dir, self.decoder) if csv_dir is not None else None
        self.window: list[tuple] = []
        self.last_key: tuple | None = None
        self.sequence = 0
        self.first_t: float | None = None
        self.last_t = 0.0
        self.guidance = GuidanceTrack()
        self.cross_track = Decimated(self.count.get(names.GUIDANCE, 0))

    def run(self, show_progress: bool) -> None:
        """Every message the analysis needs (all of them with CSV tables), then the reorder window."""
        needed = set(STAMP_ORDER) | {names.REFERENCE, names.LINKS, names.GUIDANCE}
        needed |= {names.energy(k) for k in ENERGY_TOPICS}
        topics = self.reader.topics
        wanted = None if self.tables is not None else [t for t in topics if t in needed]
        total_bytes = sum(f.stat().st_size for f in self.reader.files)
        try:
            with progress(sum(self.count[t] for t in (wanted or topics)) if self.count else None, "analyze",
                          unit="msg", enabled=show_progress and total_bytes > LONG_BAG_BYTES, unit_scale=True) as bar:
                for m in self.reader.messages(topics=wanted):
                    bar.update()
                    msg = self.take(m.topic, m.data)
                    if self.tables is not None:  # rosbags' message objects, flattened field by field
                        self.tables.add(m.topic, m.log_time, m.data, None if m.topic in JOINT_STATE_TOPICS else msg)
                while self.window:
                    self.release(*heapq.heappop(self.window))
        finally:
            if self.tables is not None:
                self.tables.close()
        if self.first_t is None:
            raise AnalysisError(f"{names.JOINT_STATES} carries no velocity and effort: nothing to integrate")

    def take(self, topic: str, data: bytes) -> Any:
        """One message: into the reorder window, a series, the outlines or the monitor's figures; the
        decoded message (None where it was not decoded)."""
        if topic in STAMP_ORDER:
            return self.hold_in_order(topic, data)
        msg = None
        if topic == names.REFERENCE:
            msg = self.decoder.decode(topic, data)
            self.series["phi_ref"].add(stamp_seconds(msg.header.stamp), msg.position)
        elif topic == names.LINKS:
            if self.links_seen in self.keep_links:
                msg = self.decoder.decode(topic, data)
                self.links.append((stamp_seconds(msg.header.stamp),
                                   np.array([[q.position.x, q.position.y] for q in msg.poses])))
            self.links_seen += 1
        elif topic.startswith(names.ENERGY_PREFIX + "/") and topic.rsplit("/", 1)[1] in ENERGY_TOPICS:
            self.monitor_raw[topic.rsplit("/", 1)[1]] = (topic, data)  # only the last one counts
        elif topic == names.GUIDANCE:
            msg = self.decoder.decode(topic, data)
            values = {kv.key: kv.value for st in msg.status for kv in st.values}
            self.guidance.add(stamp_seconds(msg.header.stamp), values)
            if "cross_track_error" in values:
                self.cross_track.add(stamp_seconds(msg.header.stamp), [float(values["cross_track_error"])])
        return msg

    def hold_in_order(self, topic: str, data: bytes) -> Any:
        """In stamp order, each state before the command answering it: the order the live monitor sees in
        lockstep, whatever order the recorder received them in."""
        if topic in JOINT_STATE_TOPICS:
            msg: Any = self.decoder.joint_state(topic, data)
            stamp = msg.stamp_ns
        else:
            msg = self.decoder.decode(topic, data)
            stamp = stamp_ns(msg.header.stamp)
        key = (stamp, STAMP_ORDER[topic], self.sequence)
        self.sequence += 1
        heapq.heappush(self.window, (key, topic, msg))
        if len(self.window) > REORDER_WINDOW:
            self.release(*heapq.heappop(self.window))
        return msg

    def release(self, key: tuple, topic: str, msg: Any) -> None:
        """The oldest message of the window goes to the energy book."""
        if self.last_key is not None and key < self.last_key:
            raise AnalysisError(f"{topic} at t = {stamp_seconds(key[0]):.6f} s arrives more than "
                                f"{REORDER_WINDOW} messages out of stamp order; the bag cannot be analysed in one pass")
        self.last_key = key
        self.consume(topic, msg, stamp_seconds(key[0]))

    def consume(self, topic: str, msg: Any, t: float) -> None:
        """One of the energy book's inputs, at its stamp t."""
        book, series = self.book, self.series
        if topic == names.JOINT_STATES:
            full = len(msg.velocity) and len(msg.effort)
            if full and book.add_joint_sample(t, msg.effort, msg.velocity):
                self.first_t = t if self.first_t is None else self.first_t
                self.last_t = t
                self.scan.add(t, msg.position)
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

    def result(self, period: float, extra: dict) -> tuple[dict, dict]:
        """(the summary, the data the plots and the animation draw)."""
        book, series = self.book, self.series
        monitor = {k: float(self.decoder.decode(topic, data).data) for k, (topic, data) in self.monitor_raw.items()}
        first_t = self.first_t if self.first_t is not None else 0.0
        summary = {"v_bar": book.v_bar, "p_avg": book.p_avg, "energy": book.energy, "cot": book.cot,
                   "distance": book.distance, "sim_time": self.last_t - first_t,
                   "gait_period": period, "cycles": len(book.energy_integral.completed),
                   "first_stamp": book.first_stamp, **self.scan.result()}
        summary.update({f"monitor_{k}": monitor.get(k, math.nan) for k in ENERGY_TOPICS})
        summary["tracking_rms_deg"] = tracking_rms_deg(series["phi"].series, series["phi_ref"].series, period)
        waypoints = None
        if self.guidance.samples:
            try:
                waypoints = json.loads(extra.get("path_waypoints", "null"))
            except ValueError:
                waypoints = None
            length = (float(np.hypot(*np.diff(np.asarray(waypoints, float), axis=0).T).sum()) if waypoints
                      else self.guidance.path_length)
            summary.update(self.guidance.summary(), path_length=length, energy_per_meter=book.energy / length)
        return summary, {"series": {k: v.series for k, v in series.items()}, "links": self.links,
                         "robot": self.robot, "guidance": self.cross_track.series, "waypoints": waypoints}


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



def is_number(value) -> bool:
    """A finite figure (a summary that went through JSON holds None for one it could not compute)."""
    return value is not None and math.isfinite(value)


def format_summary(s: dict) -> str:
    """The analysis' summary as the lines snake-bag analyze prints, beside the monitor's figures."""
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
    """``snake-bag analyze``: the exit code (2 with one line for a bag it cannot analyse)."""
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
        from snake_energy.analysis import plots as drawing  # costly: matplotlib

        summary, data = analyze(bag, args.gait_period, args.preset, args.n, out if args.csv else None,
                                frames=drawing.ANIMATION_FRAMES if args.animate else 0,
                                show_progress=not args.no_progress)
        plots = [] if args.no_plots else drawing.plot(data, out)
        if args.animate is not None:
            summary["animation"] = str(drawing.animate(data, args.animate))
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
