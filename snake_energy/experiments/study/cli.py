"""``snake-study NAME``: run one of the paper's studies (or a custom grid) and write CSV, figures, report.

    snake-study {fig2,...,fig7,all,custom} [--out DIR] [--jobs N] [--scheduler tcp://host:port]
                [--preset P] [--grid FILE.yaml] [--variants | --no-variants] [--engine fast|reference]
                [--method Radau|TR-BDF2|BDF|LSODA] [--rtol R] [--t-max S] [--no-progress]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from snake_energy.experiments.study.grid import FIGURES, Case, GridError, study_cases, variant_cases
from snake_energy.experiments.study.report import figure, write_csv, write_report
from snake_energy.experiments.study.runner import T_MAX, dask_executor, run_case, run_cases, warm_up
from snake_sim import defaults
from snake_sim.cli.help_format import DefaultsHelpFormatter
from snake_sim.robot.params import ParameterError, load_preset

STUDIES = (*FIGURES, "all", "custom")


class _Task:
    """Picklable run_case with fixed solver options (for process pools and Dask workers)."""

    def __init__(self, engine: str, rtol: float, t_max: float, extrapolate: bool = True, method: str = "Radau") -> None:
        self.engine, self.rtol, self.t_max, self.extrapolate, self.method = engine, rtol, t_max, extrapolate, method

    def __call__(self, case: Case) -> dict:
        """The case's row."""
        return run_case(case, engine=self.engine, rtol=self.rtol, atol=self.rtol, t_max=self.t_max,
                        extrapolate=self.extrapolate, method=self.method)


def build_parser() -> argparse.ArgumentParser:
    """snake-study's arguments."""
    parser = argparse.ArgumentParser(prog="snake-study", formatter_class=DefaultsHelpFormatter,
                                     description="The paper's parameter studies (Figs. 2-7).")
    parser.add_argument("name", choices=STUDIES)
    parser.add_argument("--out", type=Path, default=None, help="output directory (default out/study_NAME)")
    parser.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    parser.add_argument("--scheduler", default=None, help="run on a Dask cluster, e.g. tcp://host:8786")
    parser.add_argument("--preset", default=defaults.PRESET,
                        help="robot preset: a name in config/robots or a path to a robot YAML file")
    parser.add_argument("--grid", type=Path, default=None, help="YAML grid for the custom study")
    parser.add_argument("--variants", dest="variants", action="store_true", default=None,
                        help="also rerun the delta sweeps under each reading of the paper (default for all)")
    parser.add_argument("--no-variants", dest="variants", action="store_false")
    parser.add_argument("--engine", choices=("fast", "reference"), default="fast",
                        help="fast: compiled, finished in closed form once periodic; reference: scipy, numpy model")
    parser.add_argument("--method", default="Radau", choices=("Radau", "TR-BDF2", "BDF", "LSODA"),
                        help="Radau IIA 5 (default; both engines), TR-BDF2 (the paper's ode23tb method; fast engine), "
                             "BDF or LSODA (reference engine)")
    parser.add_argument("--rtol", type=float, default=1e-4, help="relative and absolute tolerance (paper: 1e-4)")
    parser.add_argument("--t-max", type=float, default=T_MAX,
                        help="s of simulated time before giving up on a swim that never settles (default %(default)g)")
    parser.add_argument("--no-extrapolate", dest="extrapolate", action="store_false",
                        help="integrate every swim to the distance instead of finishing settled ones in closed form")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def cases_of(parser: argparse.ArgumentParser, args: argparse.Namespace) -> list:
    """The study's swims, the arguments checked (parser.error for an impossible one)."""
    if args.jobs is not None and args.jobs < 1:
        parser.error("--jobs must be >= 1")
    if not (0 < args.rtol < 1) or not args.t_max > 0:
        parser.error("--rtol must be in (0, 1) and --t-max > 0")
    if args.method in (("BDF", "LSODA") if args.engine == "fast" else ("TR-BDF2",)):
        parser.error(f"--method {args.method} is not available with --engine {args.engine}")
    try:
        cases = study_cases(args.name, args.grid)
    except GridError as exc:
        parser.error(str(exc))
    if args.preset != defaults.PRESET:
        try:
            load_preset(args.preset)  # a bad name or file is one line here, not a traceback from a worker
        except ParameterError as exc:
            parser.error(str(exc))
        cases = [replace(c, preset=args.preset) for c in cases]
    if args.name == "all" if args.variants is None else args.variants:
        cases += variant_cases(cases)
    return cases


def run(cases: list, args: argparse.Namespace) -> tuple[list[dict], int]:
    """(the rows, the workers that ran them) on the process pool or the Dask cluster."""
    task = _Task(args.engine, args.rtol, args.t_max, args.extrapolate and args.engine == "fast", args.method)
    client = None
    try:
        if args.scheduler:
            client, executor = dask_executor(args.scheduler)
            workers = len(client.scheduler_info().get("workers", {}))
        else:
            executor = None
            workers = args.jobs or os.cpu_count() or 1
            if args.engine == "fast":
                warm_up()  # compile once here; the workers load numba's cache
        return run_cases(cases, executor=executor, jobs=args.jobs, progress=not args.no_progress, task=task), workers
    finally:
        if client is not None:
            client.close()


def main(argv: list[str] | None = None) -> int:
    """snake-study: the study's swims, then its CSV, figures and report."""
    parser = build_parser()
    args = parser.parse_args(argv)
    cases = cases_of(parser, args)
    out = args.out or Path("out") / f"study_{args.name}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # under a file, or not writable: before any swim runs
        parser.error(f"cannot write to {out}: {exc.strerror or exc}")
    start = time.monotonic()
    try:
        rows, workers = run(cases, args)
    except (OSError, TimeoutError) as exc:
        print(f"snake-study: {exc}", file=sys.stderr)
        return 2
    wall = time.monotonic() - start
    csv_path = write_csv(rows, out / f"{args.name}.csv")
    figs = [p for name in FIGURES if (p := figure(rows, name, out / f"{name}.png")) is not None]
    meta = {"engine": args.engine, "method": args.method, "rtol": args.rtol, "wall": wall}
    report = write_report(rows, out, f"Study {args.name}", {**meta, "workers": workers})
    print(f"snake-study {args.name}: {len(rows)} swims in {wall:.1f} s; {csv_path}, {len(figs)} figures, {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
