"""``snake-swim``: one continuous-time swim of the paper's model, summarised (or as one JSON object);
with ``--path FILE.yaml`` a path-following swim (LOS / integral LOS) on the nodes' fixed-step engine."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

import yaml

from snake_control.controller import GaitController
from snake_control.gait import GAIT_SHAPES, Gait, GaitError
from snake_control.guidance import PathSpec
from snake_control.pd import FEEDFORWARDS, ControllerError, JointPD
from snake_energy.experiments.path_swim import path_swim
from snake_energy.experiments.swim import SwimError, SwimOptions, simulate_swim
from snake_sim import defaults
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.cli.json_output import json_safe, per_cycle
from snake_sim.robot.params import ParameterError, load_preset


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # exit code 2 with a one-line reason, as argparse does
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    """snake-swim's arguments."""
    p = _Parser(prog="snake-swim", formatter_class=DefaultsHelpFormatter,
                description="Swim the underwater snake robot (Kelasidi et al.) until it has "
                "travelled --distance, and report forward velocity, average power and cost of transportation. "
                "Angles in degrees, omega in deg/s, as in the paper.")
    p.add_argument("--n", type=int, default=None, help=f"number of links (default: the preset's, {defaults.N_LINKS})")
    p.add_argument("--gait", choices=GAIT_SHAPES, default=defaults.GAIT, help="gait family (eq. 19)")
    p.add_argument("--alpha", type=float, default=defaults.ALPHA_DEG, help="amplitude, deg (default %(default)g)")
    p.add_argument("--omega", type=float, default=defaults.OMEGA_DEG_S, help="frequency, deg/s (default %(default)g)")
    p.add_argument("--delta", type=float, default=defaults.DELTA_DEG,
                   help="phase shift between joints, deg (default %(default)g)")
    p.add_argument("--gamma", type=float, default=defaults.GAMMA_DEG, help="joint offset, deg (default %(default)g)")
    p.add_argument("--distance", type=float, default=defaults.DISTANCE, help="m to swim (default %(default)g)")
    p.add_argument("--current", type=float, nargs=2, metavar=("VX", "VY"), default=None,
                   help="constant ocean current, m/s (default: the preset's, 0 0)")
    p.add_argument("--preset", default=defaults.PRESET,
                   help="robot: a preset name in config/robots or a path to a robot YAML file (default %(default)s)")
    p.add_argument("--kp", type=float, default=defaults.KP, help="proportional joint gain k_p (eq. 20), N m/rad")
    p.add_argument("--kd", type=float, default=defaults.KD, help="derivative joint gain k_d (eq. 20), N m s/rad")
    p.add_argument("--feedforward", choices=FEEDFORWARDS, default=defaults.FEEDFORWARD,
                   help="eq. 20 feedforward: phidd* (default), the printed phid*, or none")
    p.add_argument("--initial-rates", choices=("gait", "zero"), default="gait",
                   help="initial joint rates: the gait's phid*(0), or zero")
    p.add_argument("--t-max", type=float, default=400.0, help="time cap, s (default 400)")
    p.add_argument("--rtol", type=float, default=1e-4, help="solver relative tolerance (the paper's)")
    p.add_argument("--atol", type=float, default=1e-4, help="solver absolute tolerance (the paper's)")
    p.add_argument("--method", default="Radau", choices=("Radau", "BDF", "LSODA"), help="scipy solver")
    p.add_argument("--steady-cycles", type=int, default=2, help="cycles averaged for the steady-state figures")
    p.add_argument("--json", action="store_true", help="print exactly one JSON object on stdout")
    p.add_argument("--joint-limit", type=float, default=defaults.JOINT_LIMIT_DEG,
                   help="deg; a gait whose reference exceeds it is refused (default %(default)g)")
    p.add_argument("--allow-beyond-joint-limit", action="store_true",
                   help="swim a gait whose reference exceeds --joint-limit anyway")
    p.add_argument("--path", type=Path, default=None, metavar="FILE.yaml",
                   help="follow this path (waypoints, guidance los|ilos, ...; docs/guidance.md) instead of swimming "
                        "straight to --distance")
    p.add_argument("--initial-pose", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "YAW"),
                   help="start of a --path swim: CM position (m) and heading (deg)")
    return p


def load_path(path: Path):


    """The path file's PathSpec; a one-line error for one that cannot be read."""
    try:
        data = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"cannot read the path file {path}: {exc}") from None
    return PathSpec.from_mapping(data)


def run_path(args: argparse.Namespace) -> dict:
    """A path-following swim on the fixed-step engine the nodes use (snake_energy.experiments.path_swim)."""
    spec = load_path(args.path)
    robot = load_preset(args.preset, n=args.n, current=None if args.current is None else tuple(args.current))
    gait = Gait.from_degrees(robot.n, args.alpha, args.omega, args.delta, args.gamma, shape=args.gait)
    controller = GaitController(gait, JointPD.create(robot.n - 1, args.kp, args.kd, args.feedforward))
    x, y, yaw = args.initial_pose
    start = time.perf_counter()
    result = path_swim(controller, spec, preset=args.preset, n=robot.n, current=robot.current,
                       initial_pose=(x, y, math.radians(yaw)), t_max=args.t_max)
    summary = {**result.metrics(), "wall_time": time.perf_counter() - start,
               "waypoints": [list(p) for p in spec.waypoints], "guidance": spec.guidance,
               "final_position": result.position[-1].tolist(),
               "parameters": {"n": robot.n, "gait": args.gait, "alpha_deg": args.alpha, "omega_deg_s": args.omega,
                              "delta_deg": args.delta, "gamma_deg": args.gamma, "current": list(robot.current),
                              "preset": args.preset, "initial_pose": [x, y, yaw], "t_max": args.t_max,
                              "path_file": str(args.path)}}
    return summary


def format_path_summary(s: dict) -> str:
    """A path swim's summary as snake-swim prints it."""
    p = s["parameters"]
    return "\n".join([
        f"underwater snake, path following ({s['guidance']}): n = {p['n']}, {p['gait']}, alpha = {p['alpha_deg']:g} "
        f"deg, omega = {p['omega_deg_s']:g} deg/s, delta = {p['delta_deg']:g} deg, current {p['current']} m/s",
        f"  ended:                  {s['ended']} after {s['time']:.2f} s ({s['waypoints_reached']} of "
        f"{len(s['waypoints']) - 1} waypoints reached)",
        f"  path length:            {s['path_length']:.3f} m",
        f"  energy:                 {s['energy']:.4f} J ({s['energy_per_meter']:.4f} J/m, COT along the path "
        f"{s['cot_path']:.5f})",
        f"  cross-track error:      final {s['cross_track_final']:+.4f} m, RMS after settling "
        f"{s['cross_track_rms']:.4f} m" + ("" if s["settled_at"] is None else f" (from t = {s['settled_at']:.1f} s)"),
        f"  largest joint offset:   {s['max_offset_deg']:.2f} deg",
        f"  wall time:              {s['wall_time']:.2f} s"])


def run(args: argparse.Namespace) -> dict:
    """The swim the arguments describe, as a JSON-ready summary."""
    opts = SwimOptions(distance=args.distance, t_max=args.t_max, method=args.method, rtol=args.rtol,
                       atol=args.atol, steady_cycles=args.steady_cycles, initial_rates=args.initial_rates)
    start = time.perf_counter()
    result = simulate_swim(n=args.n, gait=args.gait, alpha=args.alpha, omega=args.omega, delta=args.delta,
                           gamma=args.gamma, distance=args.distance, preset=args.preset,
                           current=None if args.current is None else tuple(args.current), kp=args.kp,
                           kd=args.kd, feedforward=args.feedforward, options=opts)
    wall = time.perf_counter() - start
    params = result.model.params
    m = result.metrics
    return {
        "v_bar": m.v_bar, "p_avg": m.p_avg, "energy": m.energy, "cot": m.cot,
        "time_to_distance": m.time_to_distance, "reached": m.reached, "heading_change": m.heading_change,
        "distance": m.distance, "end_time": m.end_time,
        "v_bar_whole_run": m.v_bar_whole_run, "p_avg_whole_run": m.p_avg_whole_run,
        "steady_cycles": m.steady_cycles, "wall_time": wall,
        "max_joint_angle_deg": math.degrees(result.max_joint_angle),
        "links_cross_at": result.first_link_crossing,  # s; null: the body never folded onto itself
        "parameters": {
            "n": params.n, "gait": args.gait, "alpha_deg": args.alpha, "omega_deg_s": args.omega,
            "delta_deg": args.delta, "gamma_deg": args.gamma, "distance": args.distance,
            "current": list(params.current), "preset": args.preset, "kp": args.kp, "kd": args.kd,
            "feedforward": args.feedforward, "initial_rates": args.initial_rates, "method": args.method,
            "rtol": args.rtol, "atol": args.atol, "t_max": args.t_max, "robot": params.to_dict(),
        },
    }


def format_summary(s: dict) -> str:
    """A swim's summary as snake-swim prints it."""
    p = s["parameters"]
    period = 360.0 / p["omega_deg_s"] if p.get("omega_deg_s") else None
    lines = [
        f"underwater snake: n = {p['n']}, {p['gait']}, alpha = {p['alpha_deg']:g} deg, omega = {p['omega_deg_s']:g} "
        f"deg/s, delta = {p['delta_deg']:g} deg, gamma = {p['gamma_deg']:g} deg, preset {p['preset']} "
        f"(l = {p['robot']['l']:g} m)",
        f"  reached {p['distance']:g} m:      {'yes' if s['reached'] else 'NO'}"
        + (f" after {s['time_to_distance']:.3f} s" if s["reached"] else f" (stopped at {s['end_time']:.1f} s, "
           f"{s['distance']:.3f} m)"),
        f"  forward velocity v_bar: {per_cycle(s['v_bar'], '.4f', 'm/s', period)}"
        + (f"  (steady state, last {s['steady_cycles']:g} cycles)" if s["steady_cycles"] else ""),
        f"  average power P_avg:    {per_cycle(s['p_avg'], '.4f', 'W', period)}"
        + ("    (steady state)" if s["steady_cycles"] else ""),
        f"  energy 0..distance:     {s['energy']:.4f} J    (start-up included)",
        f"  cost of transportation: {s['cot']:.5f}",
        f"  heading change:         {math.degrees(s['heading_change']):.2f} deg",
        f"  largest joint angle:    {s['max_joint_angle_deg']:.2f} deg"
        + ("" if s["links_cross_at"] is None else f"  (WARNING: links cross from t = {s['links_cross_at']:.2f} s)"),
        f"  wall time:              {s['wall_time']:.2f} s",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """``snake-swim``: the exit code (2 with one line for an impossible argument)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if not args.omega > 0:
            parser.error(f"--omega must be > 0 deg/s, got {args.omega}")
        try:
            n = args.n if args.n is not None else load_preset(args.preset).n
        except ParameterError as exc:
            parser.error(str(exc))
        if not 2 <= n <= defaults.MAX_LINKS:
            parser.error(f"--n must be 2..{defaults.MAX_LINKS}, got {n}")
        peak = math.degrees(Gait.from_degrees(n, args.alpha, args.omega, args.delta, args.gamma,
                                              shape=args.gait).peak_joint_angle)
        if peak >= defaults.MAX_JOINT_ANGLE_DEG:
            parser.error(f"the gait reaches joint angles of {peak:.4g} deg: no joint turns "
                         f"{defaults.MAX_JOINT_ANGLE_DEG:g} deg or more, even with --allow-beyond-joint-limit")
        if peak > args.joint_limit and not args.allow_beyond_joint_limit:
            parser.error(f"the gait reaches joint angles of {peak:.4g} deg, beyond the joint limit of "
                         f"{args.joint_limit:g} deg (--joint-limit); --allow-beyond-joint-limit swims it anyway")
        summary = run_path(args) if args.path is not None else run(args)
    except (ParameterError, GaitError, ControllerError, ValueError) as exc:
        parser.error(str(exc))
    except SwimError as exc:
        print(f"snake-swim: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(json_safe(summary)))
    else:
        print(format_path_summary(summary) if args.path is not None else format_summary(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())
