"""Study speed and fidelity: per-swim time of the reference path (scipy Radau, numpy, every cycle
integrated) and the fast path (compiled Radau IIA 5, finished in closed form once the swim is
periodic), both at the paper's tolerance 1e-4 and the study's time cap, on a sample of the `all` grid;
the per-swim ratios (median and mean); the fast rows' largest relative error against the same swims
integrated to the end at rtol = atol = 1e-10 (the compiled Radau, which test_study holds to scipy's at
1e-9 within 1e-6), also for `--method TR-BDF2`; the projected wall time of `snake-study all` on this
machine's cores, and the measured one (--no-all skips it).

    .venv/bin/python benchmarks/bench_study.py [--sample 12] [--fidelity-sample 24] [--no-all]

Targets on 2 cores: fast >= 50x the reference per swim (median); rows within 1e-3 of the converged
values; `snake-study all` <= 40 s.
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from snake_energy.experiments.study.grid import study_cases, variant_cases  # noqa: E402
from snake_energy.experiments.study.runner import run_case, warm_up  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sample", type=int, default=12, help="swims per engine (stratified over n)")
    parser.add_argument("--fidelity-sample", type=int, default=24, help="swims for the fidelity check (0: skip)")
    parser.add_argument("--no-all", dest="all", action="store_false", help="do not run and time `snake-study all`")
    args = parser.parse_args()
    cases = study_cases("all")
    rng = random.Random(1)
    sample = [c for n in (5, 10, 20) for c in rng.sample([c for c in cases if c.n == n], args.sample // 3)]
    warm_up()
    fast_t, ref_t = [], []
    print(f"{'case':44s} {'reference [s]':>13s} {'fast [s]':>9s} {'ratio':>6s}  fast path")
    for c in sample:
        row = run_case(c, engine="fast")
        fast = row["wall_seconds"]
        ref = run_case(c, engine="reference")["wall_seconds"]
        fast_t.append(fast)
        ref_t.append(ref)
        label = f"{c.study} n={c.n} {c.gait[:3]} a={c.alpha:g} w={c.omega:g} d={c.delta:g}"
        how = (f"extrapolated after {row['extrapolated_from_cycle']} cycles" if row.get("extrapolated")
               else "integrated to the end")
        print(f"{label:44s} {ref:13.3f} {fast:9.3f} {ref / fast:6.1f}  {how}", flush=True)
    ratios = sorted(r / f for r, f in zip(ref_t, fast_t, strict=True))
    median = statistics.median(ratios)
    cores = os.cpu_count() or 1
    total = len(cases) + len(variant_cases(cases))
    per_swim = sum(fast_t) / len(fast_t)
    print(f"mean per swim: reference {sum(ref_t) / len(ref_t):.3f} s, fast {per_swim:.3f} s; per-swim ratio "
          f"median {median:.1f}x (target >= 50x), of the sums {sum(ref_t) / sum(fast_t):.1f}x")
    print(f"projected `snake-study all`: {total} swims x {per_swim:.3f} s / {cores} cores = "
          f"{total * per_swim / cores:.0f} s (target <= 40 s; {len(cases)} figure swims + variants)")
    if args.fidelity_sample:
        fidelity(cases, args.fidelity_sample)
    if args.all:
        with tempfile.TemporaryDirectory() as out:
            start = time.monotonic()
            subprocess.run([sys.executable, "-m", "snake_energy.experiments.study.cli", "all", "--out", out,
                            "--no-progress"],
                           check=True)
            print(f"measured `snake-study all`: {time.monotonic() - start:.1f} s (target <= 40 s)")


FIDELITY_KEYS = ("time_to_distance", "energy", "cot", "v_bar", "p_avg")


def fidelity(cases, count: int) -> None:
    """Largest relative error of the study's rows (fast engine, rtol 1e-4, extrapolated) per method."""
    rng = random.Random(7)
    sample = [c for n in (5, 10, 20) for c in rng.sample([c for c in cases if c.n == n], count // 3)]
    errors: dict[str, list[float]] = {"Radau": [], "TR-BDF2": []}
    for c in sample:
        tight = run_case(c, rtol=1e-10, atol=1e-10, t_max=1200.0, extrapolate=False)
        if not tight["reached"]:
            continue  # never arrives: no time, energy or COT to compare
        for method, found in errors.items():
            row = run_case(c, method=method)
            found.append(max(abs(row[k] / tight[k] - 1.0) for k in FIDELITY_KEYS if tight[k]))
    for method, found in errors.items():
        print(f"fidelity {method:7s} at rtol 1e-4 on {len(found)} swims that arrive: median "
              f"{statistics.median(found):.1e}, worst {max(found):.1e} relative (target <= 1e-3)", flush=True)


if __name__ == "__main__":
    main()
