"""Physics per 1 ms control period: the compiled integrators, in one process, interleaved.

Times FixedStepIntegrator.step (what the simulator calls once per period, impedance command on the
paper's gait) for each integrator and robot size, rounds alternating between the integrators so
that the machine's drift hits them alike, and prints the median and the ratio to rosenbrock.
Target: <= 50 us per period for n = 10 (issue: hardware-in-the-loop at 1 kHz), and for n = 20.
``rosenbrock/2`` is the W-method with two substeps (``substeps: 2``): for n = 20 still within 3.4e-5 of the
continuous model in P_avg (`fidelity_table.py --n 20 --substeps 2`; n = 10 needs three for 1e-4).

    .venv/bin/python benchmarks/bench_physics.py [--n 10 20] [--rounds 15] [--json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from snake_control import Gait, GaitController, JointPD  # noqa: E402
from snake_energy.experiments.swim import initial_state  # noqa: E402
from snake_sim import FixedStepIntegrator, SnakeModel, load_preset  # noqa: E402

INTEGRATORS = ("rosenbrock", "rosenbrock/2", "rk4")  # rosenbrock/2: two substeps (substeps: 2), for n = 20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, nargs="+", default=[10, 20])
    parser.add_argument("--rounds", type=int, default=15)
    parser.add_argument("--calls", type=int, default=200, help="periods per round")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    out = {}
    for n in args.n:
        model = SnakeModel(load_preset("paper", n=n))
        ctrl = GaitController(Gait.from_degrees(n, 20, 70, 20), JointPD.create(n - 1))
        x = initial_state(model, ctrl)
        command = ctrl.command(0.0, *model.joints(x))
        integrators = {name: FixedStepIntegrator(model, integrator=name.split("/")[0],
                                                 substeps=int(name.split("/")[1]) if "/" in name else "auto")
                       for name in INTEGRATORS}
        times: dict[str, list[float]] = {name: [] for name in INTEGRATORS}
        for integ in integrators.values():
            integ.step(x, 1e-3, command)  # compile or load the numba cache
        for _ in range(args.rounds):
            for name, integ in integrators.items():
                start = time.perf_counter()
                for _ in range(args.calls):
                    integ.step(x, 1e-3, command)
                times[name].append((time.perf_counter() - start) / args.calls * 1e6)
        for name, integ in integrators.items():
            ratio = np.array(times[name]) / np.array(times["rosenbrock"])
            out[f"n{n}_{name}"] = {"us_per_period": float(np.median(times[name])),
                                   "substeps": integ.substep_count(x, 1e-3, command.kd),
                                   "ratio_to_rosenbrock": float(np.median(ratio))}
            if not args.json:
                print(f"n = {n:2d}  {name:12s} {integ.substep_count(x, 1e-3, command.kd):2d} substeps: "
                      f"{np.median(times[name]):6.1f} us per 1 ms period (min {min(times[name]):.1f}, "
                      f"max {max(times[name]):.1f}); {np.median(ratio):.2f}x rosenbrock")
    if args.json:
        print(json.dumps(out))
    else:
        print("target: <= 50 us per period for n = 10 (and n = 20); rosenbrock/2 keeps n = 20 within 3.4e-5 of "
              "the continuous model (benchmarks/fidelity_table.py --n 20 --substeps 2)")


if __name__ == "__main__":
    main()
