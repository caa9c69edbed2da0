"""Gait optimization against the paper's grid: the paper's n = 10 robot, lateral undulation, the
front of 200 swims of `snake-optimize` against the 190 swims of the study's fig2 + fig4 grids for the
same robot and gait (alpha 20 deg x omega 30..150 deg/s, and omega 70 deg/s x alpha 10..50 deg; delta
0..90 deg), both under one reference point; the wall time of the search.

    .venv/bin/python benchmarks/bench_optimize.py [--evaluations 200] [--seeds 1 2 3]

Targets on 2 cores: hypervolume of the front >= that of the grid's non-dominated points, in <= 60 s.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from snake_energy.experiments import optimize as opt  # noqa: E402
from snake_energy.experiments.study.grid import figure_cases  # noqa: E402
from snake_energy.experiments.study.runner import run_cases, warm_up  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--evaluations", type=int, default=200)
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    args = parser.parse_args()
    space, robot = opt.SearchSpace("lateral_undulation"), opt.Robot(n=10)
    warm_up()
    cases = [c for name in ("fig2", "fig4") for c in figure_cases(name) if c.n == 10]
    start = time.monotonic()
    rows = run_cases(cases, progress=False)
    grid_wall = time.monotonic() - start
    grid = [e for e in (opt.evaluation_from_row({k: str(v) for k, v in r.items()}, space) for r in rows)
            if e is not None and e.feasible]
    G = np.array([e.objectives("power") for e in grid])
    G = G[opt.non_dominated(G)]
    print(f"grid: {len(cases)} swims ({len(grid)} feasible, {len(G)} non-dominated) in {grid_wall:.1f} s")
    for seed in args.seeds:
        result = opt.optimize(space, robot, evaluations=args.evaluations, seed=seed, progress=False)
        F = np.array([e.objectives("power") for e in result.front])
        reference = opt.reference_point(F, G)
        hv_front, hv_grid = opt.hypervolume(F, reference), opt.hypervolume(G, reference)
        print(f"seed {seed}: {len(result.evaluations)} swims in {result.wall_time:.1f} s (target <= 60 s), "
              f"{len(result.front)} on the front; hypervolume {hv_front:.5g} against the grid's {hv_grid:.5g} "
              f"= {hv_front / hv_grid:.3f}x (target >= 1); reference point P_avg {reference[1]:.4g} W", flush=True)


if __name__ == "__main__":
    main()
