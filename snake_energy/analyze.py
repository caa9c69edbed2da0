"""``snake-analyze BAG``: a recorded swim's v_bar, P_avg, energy, COT and distance, without a ROS runtime.

Reads the bag with rosbags (strict CDR checks), feeds /joint_states, /joint_command,
/snake/applied_work and /snake/odom (the energy source the live monitor used, from custom_data) through
the same :class:`~snake_energy.monitor.EnergyBook` the energy monitor uses, compares with
the monitor's recorded /snake/energy/* values, prints a summary (``--json``: one JSON object on the
last line), writes PNG plots and, with ``--csv``, one CSV per topic.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from snake_sim import defaults
from snake_sim.stamps import stamp_seconds

from .json_output import json_safe
from .monitor import COMMAND_WAIT, EnergyBook

ENERGY_TOPICS = ("p_avg", "v_bar", "energy", "cot", "distance")
STAMP_ORDER = {"/joint_states": 0, "/joint_command": 1, "/snake/applied_work": 2, "/snake/odom": 3}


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


def stamp(msg) -> float:
    """A recorded message's header stamp in seconds, as the live nodes compute it."""
    return stamp_seconds(int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec))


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


def open_reader(bag: Path):
    from rosbags.highlevel import AnyReader

    if not bag.exists():
        raise AnalysisError(f"{bag} does not exist")
    if bag.is_dir() and not (bag / "metadata.yaml").is_file():
        raise AnalysisError(f"{bag} is not a rosbag2 bag (no metadata.yaml); if the recorder was killed, "
                            f"run `recover {bag}`")
    try:
        reader = AnyReader([bag])
        reader.open()
    except Exception as exc:  # noqa: BLE001 - rosbags raises several unrelated types for unreadable files
        raise AnalysisError(f"cannot read {bag}: {exc}") from None
    return reader


def verify(bag: Path) -> None:
    """Every chunk's CRC, before any number is computed from the bag (rosbags does not check them)."""
    from snake_sim.bag.errors import BagError
    from snake_sim.bag.reader import BagReader

    try:
        with BagReader(bag) as checked:
            for _ in checked.messages():
                pass
    except BagError as exc:
        raise AnalysisError(str(exc)) from None


def custom_data(bag: Path) -> dict:
    import yaml

    meta = bag / "metadata.yaml" if bag.is_dir() else bag.parent / "metadata.yaml"
    if not meta.is_file():
        return {}
    try:
        return yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"].get("custom_data") or {}
    except (yaml.YAMLError, KeyError, TypeError):
        return {}


def analyze(bag: Path, gait_period: float | None, preset: str | None, n: int | None,
            csv_dir: Path | None = None) -> tuple[dict, dict]:
    """Summary and the series used by the plots."""
    from snake_sim.params import ParameterError, load_preset

    reader = open_reader(bag)  # first: a path that is no bag is the error to report
    reader.close()
    verify(bag)
    extra = custom_data(bag)
    period = gait_period or float(extra.get("gait_period", 0) or 0)
    if not period > 0:
        raise AnalysisError("the gait period is unknown: the bag has no custom_data gait_period; give --gait-period")
    n = n or int(extra.get("n", defaults.N_LINKS))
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
    series = {k: Series() for k in ("phi", "phi_ref", "power", "energy", "odom", "v")}
    monitor: dict[str, float] = {}
    links: list[tuple[float, np.ndarray]] = []
    writers: dict[str, tuple] = {}
    streams: list[tuple] = []
    reader = open_reader(bag)
    try:
        topics = {c.topic for c in reader.connections}
        if "/joint_states" not in topics:
            raise AnalysisError(f"{bag} has no /joint_states (topics: {', '.join(sorted(topics))})")
        if book.energy_source == "applied_work" and "/snake/applied_work" not in topics:
            raise AnalysisError(f"{bag}: its monitor counted /snake/applied_work, which was not recorded")
        for conn, _log_time, raw in reader.messages():
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # noqa: BLE001 - any decoding failure is the bag's, not ours
                raise AnalysisError(f"{conn.topic}: message cannot be decoded as {conn.msgtype}: {exc}") from None
            if csv_dir is not None:
                row: dict = {"log_time_ns": _log_time}
                _flatten("", msg, row)
                if conn.topic not in writers:
                    f = (csv_dir / (conn.topic.strip("/").replace("/", "__") + ".csv")).open("w", newline="")
                    w = csv.DictWriter(f, fieldnames=list(row), extrasaction="ignore")
                    w.writeheader()
                    writers[conn.topic] = (f, w)
                writers[conn.topic][1].writerow(row)
            topic = conn.topic
            if topic in STAMP_ORDER:
                # In stamp order below, each state before the command answering it: the order the live
                # monitor sees in lockstep, whatever order the recorder received them in.
                key = (msg.header.stamp.sec, msg.header.stamp.nanosec, STAMP_ORDER[topic], len(streams))
                streams.append((key, topic, msg))
            elif topic == "/snake/joint_reference":
                series["phi_ref"].add(stamp(msg), msg.position)
            elif topic == "/snake/links":
                links.append((stamp(msg), np.array([[q.position.x, q.position.y] for q in msg.poses])))
            elif topic.startswith("/snake/energy/") and topic.rsplit("/", 1)[1] in ENERGY_TOPICS:
                monitor[topic.rsplit("/", 1)[1]] = float(msg.data)
    finally:
        reader.close()
        for f, _ in writers.values():
            f.close()
    for _key, topic, msg in sorted(streams, key=lambda item: item[0]):
        if topic == "/joint_states":
            full = len(msg.velocity) and len(msg.effort)
            if full and book.add_joint_sample(stamp(msg), msg.effort, msg.velocity):
                series["phi"].add(stamp(msg), msg.position)
                series["power"].add(stamp(msg), [book.power])
                series["energy"].add(stamp(msg), [book.energy])
        elif topic == "/joint_command" and len(msg.effort):
            book.add_command(stamp(msg), msg.effort)
        elif topic == "/snake/applied_work" and len(msg.position) == 1 and len(msg.velocity) == 1:
            book.add_applied_work(stamp(msg), float(msg.position[0]), float(msg.velocity[0]))
        elif topic == "/snake/odom":
            p = msg.pose.pose.position
            if book.add_pose_sample(stamp(msg), p.x, p.y, msg.twist.twist.linear.x):
                series["odom"].add(stamp(msg), [p.x, p.y])
                series["v"].add(stamp(msg), [msg.twist.twist.linear.x])
    if not series["phi"].t:
        raise AnalysisError("/joint_states carries no velocity and effort: nothing to integrate")
    summary = {"v_bar": book.v_bar, "p_avg": book.p_avg, "energy": book.energy, "cot": book.cot,
               "distance": book.distance, "sim_time": series["phi"].t[-1] - series["phi"].t[0],
               "gait_period": period, "cycles": len(book.energy_integral.completed),
               "first_stamp": book.first_stamp, **validity(robot, *series["phi"].arrays())}
    summary.update({f"monitor_{k}": monitor.get(k, math.nan) for k in ENERGY_TOPICS})
    return summary, {"series": series, "links": links}


def validity(robot, t: np.ndarray, phi: np.ndarray) -> dict:
    """The largest joint angle and when links first crossed (None: never), from the joint angles alone."""
    from snake_sim.geometry import body_states, first_crossing
    from snake_sim.model import SnakeModel
    from snake_sim.params import load_preset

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

    fig, ax = plt.subplots(figsize=(9, 3.5))
    tv, v = s["v"].arrays()
    if len(tv):
        ax.plot(tv, v[:, 0])
    ax.set(xlabel="t [s]", ylabel="forward velocity [m/s]", title="Forward velocity (eq. 3)")
    written.append(_save(fig, out / "forward_velocity.png"))
    return written


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def format_summary(s: dict) -> str:
    def row(label: str, key: str, unit: str) -> str:
        mine, theirs = (math.nan if s.get(k) is None else s[k] for k in (key, f"monitor_{key}"))
        rel = abs(mine - theirs) / abs(theirs) if math.isfinite(theirs) and theirs else math.nan
        return f"  {label:24s} {mine:12.6g} {unit:5s} (energy monitor {theirs:.6g}, rel. diff {rel:.1e})"

    late = s.get("first_stamp") or 0.0
    return "\n".join([f"bag analysis ({s['cycles']} gait cycles of {s['gait_period']:.4f} s, "
                      f"{s['sim_time']:.3f} s of joint states"
                      + (f"; recording started at t = {late:.3f} s: energy and COT count from there)" if late else ")"),
                      row("forward velocity v_bar", "v_bar", "m/s"), row("average power P_avg", "p_avg", "W"),
                      row("energy", "energy", "J"), row("cost of transportation", "cot", ""),
                      row("distance", "distance", "m"),
                      f"  largest joint angle      {s['max_joint_angle_deg']:12.6g} deg"
                      + ("" if s.get("links_cross_at") is None else
                         f"  (WARNING: links cross from t = {s['links_cross_at']:.3f} s; the model has no contact)")])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="snake-analyze", description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path)
    parser.add_argument("--out", type=Path, default=None, help="directory for plots and CSVs (default BAG/analysis)")
    parser.add_argument("--csv", action="store_true", help="also write one CSV per topic")
    parser.add_argument("--json", action="store_true", help="summary as one JSON object on the last line")
    parser.add_argument("--no-plots", action="store_true")
    parser.add_argument("--gait-period", type=float, default=None, help="s (default: from the bag's custom_data)")
    parser.add_argument("--preset", default=None, help="robot preset (default: from the bag, else paper)")
    parser.add_argument("--n", type=int, default=None, help="number of links (default: from the bag, else 10)")
    args = parser.parse_args(argv)
    bag = args.bag.resolve()
    out = args.out or ((bag if bag.is_dir() else bag.parent) / "analysis")
    try:
        open_reader(bag).close()  # no output directory for something that is not a bag
        if args.csv or not args.no_plots:
            out.mkdir(parents=True, exist_ok=True)
        summary, data = analyze(bag, args.gait_period, args.preset, args.n, out if args.csv else None)
        plots = [] if args.no_plots else plot(data, out)
    except AnalysisError as exc:
        print(f"snake-analyze: {exc}", file=sys.stderr)
        return 2
    summary["plots"] = [str(p) for p in plots]
    if args.json:
        print(json.dumps(json_safe(summary)))
    else:
        print(format_summary(summary))
        if plots:
            print(f"  plots: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
