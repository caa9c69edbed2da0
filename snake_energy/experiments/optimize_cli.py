"""``snake-optimize``: the Pareto front of v_bar against P_avg (or COT) for a robot and a gait family.

    snake-optimize [--preset P] [--n N] [--current VX VY] [--gait lateral_undulation|eel_like|envelope]
                   [--objective power|cot] [--alpha LO HI] [--omega LO HI] [--delta LO HI] [--envelope LO HI]
                   [--max-torque NM] [--evaluations 200] [--seed 1] [--batch B] [--jobs N] [--scheduler tcp://...]
                   [--target-speed V] [--compare study.csv] [--out DIR] [--json] [--no-progress]

Writes to ``--out`` (default out/optimize_<gait>_n<N>): front.csv (the non-dominated feasible gaits),
all.csv (every evaluation), front.png, report.md, and best.yaml: a ROS params file for
``swim --params-file`` and the controller node, with the least-power gait on the front that swims
at least ``--min-speed`` (default: ``--distance`` in a minute, so that a swim with it reaches its
distance), or with ``--target-speed`` the cheapest gait that swims at least that fast; it says which
it chose.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from snake_energy.experiments.optimize import (
    FAMILIES,
    OBJECTIVES,
    Evaluation,
    OptimizationResult,
    Robot,
    SearchSpace,
    best_for_speeds,
    choose_best,
    evaluation_from_row,
    hypervolume,
    non_dominated,
    optimize,
    params_file_text,
    reference_point,
    summary_dict,
)
from snake_energy.experiments.study.grid import PAPER_DELTA_MAX
from snake_energy.experiments.study.report import write_csv
from snake_energy.experiments.study.runner import dask_executor
from snake_sim import defaults
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.cli.json_output import json_safe
from snake_sim.robot.params import ParameterError, config_dir, load_preset

SECOND = {"power": ("p_avg", "P_avg [W]"), "cot": ("cot", "COT")}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """snake-optimize's arguments."""
    p = argparse.ArgumentParser(prog="snake-optimize", formatter_class=DefaultsHelpFormatter,
                                description=__doc__.splitlines()[0])
    p.add_argument("--preset", default=defaults.PRESET, help="robot: a preset name or a path to a robot YAML file")
    p.add_argument("--n", type=int, default=None, help="links (default: the preset's)")
    p.add_argument("--current", type=float, nargs=2, default=None, metavar=("VX", "VY"),
                   help="constant current, m/s (default: the preset's)")
    p.add_argument("--gait", choices=FAMILIES, default=defaults.GAIT,
                   help="gait family; envelope: g(i) linear from tail to head, both searched")
    p.add_argument("--objective", choices=OBJECTIVES, default="power",
                   help="second objective to minimize beside maximizing v_bar (default power = P_avg)")
    p.add_argument("--alpha", type=float, nargs=2, default=(5.0, 50.0), metavar=("LO", "HI"),
                   help="amplitude bounds, deg")
    p.add_argument("--omega", type=float, nargs=2, default=(30.0, 150.0), metavar=("LO", "HI"),
                   help="frequency bounds, deg/s")
    p.add_argument("--delta", type=float, nargs=2, default=(0.0, 90.0), metavar=("LO", "HI"),
                   help="phase offset bounds, deg")
    p.add_argument("--envelope", type=float, nargs=2, default=(0.0, 1.0), metavar=("LO", "HI"),
                   help="bounds of g at the tail and at the head (envelope family)")
    p.add_argument("--max-torque", type=float, default=None, help="joint torque limit, N m (a constraint)")
    p.add_argument("--joint-limit", type=float, default=defaults.JOINT_LIMIT_DEG, help="deg (a constraint)")
    p.add_argument("--distance", type=float, default=defaults.DISTANCE, help="m swum per evaluation")
    p.add_argument("--evaluations", type=int, default=200, help="swims for the search (whole generations)")
    p.add_argument("--batch", type=int, default=None,
                   help="gaits asked of the sampler at a time, evaluated in parallel (default max(10, workers))")
    p.add_argument("--seed", type=int, default=1, help="sampler seed (same seed, same front)")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--scheduler", default=None, help="evaluate on a Dask cluster, e.g. tcp://host:8786")
    p.add_argument("--target-speed", type=float, default=None, metavar="V",
                   help="m/s: refine the cheapest gait with v_bar >= V (up to 40 more swims)")
    p.add_argument("--min-speed", type=float, default=None, metavar="V",
                   help="m/s: without --target-speed, best.yaml is the least-power gait at least this fast "
                   f"(default: --distance in {defaults.SENSIBLE_SWIM_TIME:g} s)")
    p.add_argument("--compare", type=Path, default=None, metavar="STUDY.csv",
                   help="a snake-study CSV: its grid points for this robot and gait, drawn and compared")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: out/optimize_<gait>_n<N>)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = p.parse_args(argv)
    if args.evaluations < 10:
        p.error("--evaluations must be >= 10")
    if args.batch is not None and args.batch < 1:
        p.error("--batch must be >= 1")
    if args.jobs is not None and args.jobs < 1:
        p.error("--jobs must be >= 1")
    if args.max_torque is not None and not args.max_torque > 0:
        p.error("--max-torque must be > 0")
    if args.target_speed is not None and not args.target_speed > 0:
        p.error("--target-speed must be > 0")
    if not args.distance > 0:
        p.error("--distance must be > 0")
    if args.min_speed is None:
        args.min_speed = args.distance / defaults.SENSIBLE_SWIM_TIME
    if not (math.isfinite(args.min_speed) and args.min_speed > 0):
        p.error("--min-speed must be > 0")
    if args.compare is not None and not args.compare.is_file():
        p.error(f"--compare: no such file {args.compare}")
    return args


def grid_points(path: Path, space: SearchSpace, robot: Robot, n: int) -> list[Evaluation]:
    """The study's baseline swims of this robot and gait family inside the search bounds."""
    out = []
    with path.open() as f:
        for row in csv.DictReader(f):
            if (row.get("gait") != space.family or int(row.get("n", -1)) != n
                    or row.get("preset", defaults.PRESET) != robot.preset
                    or row.get("variant", "baseline") != "baseline"):
                continue
            ev = evaluation_from_row(row, space)
            if ev is not None:
                out.append(ev)
    return out


def rule_of_thumb(grid: list[Evaluation], family: str, n: int) -> tuple[float, list[Evaluation]]:
    """The paper's advice applied to the grid: delta = the paper's delta_max for this gait and n, alpha
    20 deg, then omega trades speed against COT (the fig2 sweep at that delta)."""
    delta = PAPER_DELTA_MAX.get((family, n))
    if delta is None:
        return math.nan, []
    line = [e for e in grid
            if e.feasible and abs(e.params["delta"] - delta) < 1e-9 and abs(e.params["alpha"] - 20) < 1e-9]
    return delta, sorted(line, key=lambda e: e.params["omega"])


def plot(result: OptimizationResult, grid: list[Evaluation], path: Path, thumb: tuple | None = None) -> Path:
    """The front against the grid and the rule of thumb, as front.png."""
    import matplotlib  # costly

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # costly: matplotlib

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    feasible = [e for e in result.evaluations if e.feasible]
    for ax, (key, label) in zip(axes, (("p_avg", "P_avg [W]"), ("cot", "COT")), strict=True):
        if grid:
            ax.plot([e.v_bar for e in grid], [getattr(e, key) for e in grid], "x", color="0.55", ms=4,
                    label="snake-study grid")
        ax.plot([e.v_bar for e in feasible], [getattr(e, key) for e in feasible], ".", color="0.8", ms=4,
                label="evaluated")
        front = sorted(result.front, key=lambda e: e.v_bar)
        ax.plot([e.v_bar for e in front], [getattr(e, key) for e in front], "o-", color="tab:red", ms=4,
                label=f"front ({'P_avg' if result.objective == 'power' else 'COT'} objective)")
        if thumb and thumb[1]:
            ax.plot([e.v_bar for e in thumb[1]], [getattr(e, key) for e in thumb[1]], "s--", color="tab:green", ms=4,
                    label=f"paper's rule: delta = delta_max = {thumb[0]:g} deg, alpha 20 deg, omega 30-150")
        if result.refined is not None:
            ax.plot([result.refined.v_bar], [getattr(result.refined, key)], "*", color="tab:blue", ms=12,
                    label="refined for the target speed")
        ax.set(xlabel="v_bar [m/s]", ylabel=label)
        if all(getattr(e, key) > 0 for e in front + grid + feasible if math.isfinite(getattr(e, key))):
            ax.set_yscale("log")  # power and COT span orders of magnitude across the speeds
        ax.legend(fontsize=7)
    axes[0].set_title("speed against power")
    axes[1].set_title("speed against cost of transportation")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def report(result: OptimizationResult, grid: list[Evaluation], args, path: Path, best: Evaluation | None,
           thumb: tuple | None = None, why: str = "") -> dict:
    """Write report.md; the comparison with the study's grid (empty without one)."""
    label = SECOND[result.objective][1]
    lines = [f"# snake-optimize: {args.gait}, preset {args.preset}, n = {args.n or 'preset'}", "",
             f"Multi-objective TPE (optuna), {len(result.evaluations)} swims, seed {args.seed}, "
             f"{result.wall_time:.1f} s; "
             f"objectives: maximize v_bar, minimize {label}; constraints v_bar > 0, joint angles <= "
             f"{args.joint_limit:g} deg, no intersecting links"
             + (f", |u| <= {args.max_torque:g} N m" if args.max_torque else "") + ".", ""]
    comparison, against_grid = grid_comparison(result, grid, args)
    lines += against_grid + thumb_lines(result, thumb) + speed_lines(result)
    if result.refined is not None:
        e = result.refined
        lines += ["", f"Refined for v_bar >= {args.target_speed:g} m/s (COBYLA from the front): alpha "
                  f"{e.params['alpha']:.4g} deg, omega {e.params['omega']:.4g} deg/s, delta {e.params['delta']:.4g} "
                  f"deg: v_bar {e.v_bar:.4g} m/s, P_avg {e.p_avg:.4g} W, COT {e.cot:.4g}."]
    if best is not None:
        lines += ["", f"best.yaml ({why}): alpha {best.params['alpha']:.4g} deg, omega {best.params['omega']:.4g} "
                  f"deg/s, delta {best.params['delta']:.4g} deg (v_bar {best.v_bar:.4g} m/s, P_avg {best.p_avg:.4g} W, "
                  f"COT {best.cot:.4g})."]
    lines += ["", "![front](front.png)", ""]
    path.write_text("\n".join(lines))
    return comparison


def grid_comparison(result: OptimizationResult, grid: list[Evaluation], args) -> tuple[dict, list[str]]:
    """(the hypervolumes of the front and the grid under one reference point, the report's lines)."""
    label = SECOND[result.objective][1]
    if not grid:
        return {}, [f"Hypervolume of the front: {result.hypervolume:.6g} (reference point v_bar = 0, {label} = "
                    f"{result.reference[1]:.4g}).", ""]
    front_points = np.array([e.objectives(result.objective) for e in result.front]).reshape(-1, 2)
    feasible_grid = [e for e in grid if e.feasible]
    grid_points_ = np.array([e.objectives(result.objective) for e in feasible_grid]).reshape(-1, 2)
    grid_front = grid_points_[non_dominated(grid_points_)] if len(grid_points_) else grid_points_
    ref = reference_point(front_points, grid_front)
    hv_front, hv_grid = hypervolume(front_points, ref), hypervolume(grid_front, ref)
    comparison = {"hypervolume_front": hv_front, "hypervolume_grid": hv_grid, "grid_points": len(grid),
                  "reference_point": ref.tolist()}
    return comparison, ["## Against the study's grid", "",
                        f"Same bounds and reference point (v_bar = 0, {label} = {ref[1]:.4g}): hypervolume of the "
                        f"front {hv_front:.6g}, of the {len(grid_front)} non-dominated of the {len(grid)} grid swims "
                        f"in {args.compare.name} {hv_grid:.6g} ({hv_front / hv_grid:.3f}x).", ""]


def thumb_lines(result: OptimizationResult, thumb: tuple | None) -> list[str]:
    """The paper's rule of thumb against the front's cheapest gait at least as fast, as a table."""
    if not (thumb and thumb[1]):
        return []
    lines = ["## The paper's rule of thumb against the front", "",
             f"delta = delta_max = {thumb[0]:g} deg (the paper's), alpha = 20 deg, omega chosen for speed; the "
             f"front's cheapest gait that is at least as fast:", "",
             "| omega [deg/s] | rule: v_bar | rule: P_avg [W] | rule: COT | front: P_avg [W] | front: COT "
             "| front gait (alpha, omega, delta) |", "| --- | --- | --- | --- | --- | --- | --- |"]
    for e in thumb[1]:
        rule = f"| {e.params['omega']:g} | {e.v_bar:.4g} | {e.p_avg:.4g} | {e.cot:.4g} |"
        match = best_for_speeds(result.front, result.objective, [e.v_bar])
        if match:
            f = match[0][1]
            gait = f"{f.params['alpha']:.3g}, {f.params['omega']:.4g}, {f.params['delta']:.3g}"
            lines.append(f"{rule} {f.p_avg:.4g} | {f.cot:.4g} | {gait} |")
        else:
            lines.append(f"{rule} - | - | faster than the front |")
    return [*lines, ""]


def speed_lines(result: OptimizationResult) -> list[str]:
    """The front's cheapest gait for each of six target speeds, as a table."""
    label = SECOND[result.objective][1]
    top = max((e.v_bar for e in result.front), default=0.0)
    speeds = [v for v in np.round(np.linspace(0, top, 7)[1:], 3) if v > 0]
    lines = [f"## The cheapest gait ({label}) for each target speed, from the front", "",
             "| v_bar >= [m/s] | alpha [deg] | omega [deg/s] | delta [deg] | v_bar [m/s] | P_avg [W] | COT |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for v, e in best_for_speeds(result.front, result.objective, speeds):
        lines.append(f"| {v:g} | {e.params['alpha']:.3g} | {e.params['omega']:.4g} | {e.params['delta']:.3g} | "
                     f"{e.v_bar:.4g} | {e.p_avg:.4g} | {e.cot:.4g} |")
    return lines


def problem(args) -> tuple[SearchSpace, Robot, int]:
    """(the search space, the robot, its n) from the arguments; ValueError or ParameterError."""
    if args.current is not None and not all(math.isfinite(v) for v in args.current):
        raise ValueError(f"--current must be two finite numbers (m/s), got {args.current}")
    if args.n is not None and not 2 <= args.n <= defaults.MAX_LINKS:
        raise ValueError(f"--n must be 2..{defaults.MAX_LINKS}, got {args.n}")
    space = SearchSpace(args.gait, tuple(args.alpha), tuple(args.omega), tuple(args.delta), tuple(args.envelope))
    robot = Robot(args.preset, args.n, None if args.current is None else tuple(args.current), args.distance,
                  args.joint_limit, args.max_torque)
    return space, robot, load_preset(args.preset, n=args.n).n


def search_with(args, space: SearchSpace, robot: Robot) -> OptimizationResult:
    """The search, on the Dask cluster of ``--scheduler`` or the process pool."""
    client = executor = None
    try:
        if args.scheduler:
            client, executor = dask_executor(args.scheduler)
        return optimize(space, robot, args.objective, args.evaluations, args.seed, args.batch, executor,
                        args.jobs, not args.no_progress, args.target_speed)
    finally:
        if client is not None:
            client.close()


def main(argv: list[str] | None = None) -> int:
    """snake-optimize: the search, then front.csv, all.csv, front.png, report.md and best.yaml."""
    args = parse_args(argv)
    try:
        space, robot, n = problem(args)
    except (ValueError, ParameterError) as exc:
        print(f"snake-optimize: {exc}", file=sys.stderr)
        return 2
    out = args.out or Path("out") / f"optimize_{args.gait}_n{n}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # under a file, or not writable: before any swim runs
        print(f"snake-optimize: cannot write to {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    try:
        result = search_with(args, space, robot)
    except (OSError, TimeoutError, ValueError) as exc:
        print(f"snake-optimize: {exc}", file=sys.stderr)
        return 2
    if not result.front:
        print("snake-optimize: no feasible gait in the bounds (every swim broke a constraint)", file=sys.stderr)
        return 1
    grid = grid_points(args.compare, space, robot, n) if args.compare else []
    thumb = rule_of_thumb(grid, args.gait, n)
    best, why = choose_best(result.front, result.refined, args.target_speed, args.min_speed)
    write_csv([e.row() for e in result.front], out / "front.csv")
    write_csv([e.row() for e in result.evaluations], out / "all.csv")
    plot(result, grid, out / "front.png", thumb)
    comparison = report(result, grid, args, out / "report.md", best, thumb, why)
    if best is not None:
        base = config_dir() / "swim.yaml"  # the swim's own file, so the rest of the setup stays as it is
        (out / "best.yaml").write_text(params_file_text(best, args.gait, robot, base.read_text() if base.is_file()
                                                        else ""))
    summary = {**summary_dict(result), **comparison, "out": str(out),
               "best": None if best is None else {**best.row(), "chosen_as": why}}
    print(json.dumps(json_safe(summary)) if args.json else summary_lines(result, comparison, best, why, out))
    return 0


def summary_lines(result: OptimizationResult, comparison: dict, best: Evaluation | None, why: str, out: Path) -> str:
    """What snake-optimize prints without --json."""
    text = (f"snake-optimize: {len(result.evaluations)} swims in {result.wall_time:.1f} s; {len(result.front)} "
            f"gaits on the front (v_bar {result.front[0].v_bar:.4g}..{result.front[-1].v_bar:.4g} m/s), "
            f"hypervolume {result.hypervolume:.6g}"
            + (f" (grid {comparison['hypervolume_grid']:.6g})" if comparison else "") + f"; {out}")
    if best is not None:
        text += f"\nbest.yaml: {why}: v_bar {best.v_bar:.4g} m/s, P_avg {best.p_avg:.4g} W, COT {best.cot:.4g}"
    return text


if __name__ == "__main__":
    sys.exit(main())
