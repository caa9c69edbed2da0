"""Sampled-control fidelity: v_bar and P_avg error of the lockstep simulator against the continuous model.

For each control period and command mode, runs the fixed-step engine exactly as the lockstep
simulator does (the ROS test `test_lockstep_three_processes_equal_the_ros_free_engine` shows the
node suite reproduces it to 1e-9) over the gait cycles up to the one in which the paper's n = 10 robot
reaches 4 m, and prints the relative error of that cycle's v_bar and P_avg (P_avg both from the
simulator's exact per-period work and from the energy monitor's estimate from the topics).

    .venv/bin/python benchmarks/fidelity_table.py [--periods 0.25 0.5 1 2 5] [--n 10] [--substeps auto]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from snake_control.controller import GaitController  # noqa: E402
from snake_control.gait import Gait  # noqa: E402
from snake_control.pd import JointPD  # noqa: E402
from snake_energy.experiments.swim import SwimOptions, initial_state, swim  # noqa: E402
from snake_energy.monitor import EnergyBook  # noqa: E402
from snake_sim.engine.sampled import run_sampled  # noqa: E402
from snake_sim.physics.fixed_step import FixedStepIntegrator, SimulationDiverged  # noqa: E402
from snake_sim.physics.methods import INTEGRATORS  # noqa: E402
from snake_sim.physics.model import SnakeModel  # noqa: E402
from snake_sim.robot.params import load_preset  # noqa: E402


def cycle_metrics(model, run, period: float, cycle: int, dt: float, total_mass: float) -> dict[str, float]:
    k0, k1 = (round((cycle - 1) * period / dt), round(cycle * period / dt))
    span = (k1 - k0) * dt  # the sampled cycle (a whole number of periods)
    v = np.array([model.forward_velocity(x) for x in run.x[k0 : k1 + 1]])
    book = EnergyBook(total_mass, span)
    book.add_joint_sample(run.t[k0], run.effort[k0], run.phid[k0])
    for k in range(k0, k1):
        book.add_command(run.t[k], run.command_effort[k])
        book.add_joint_sample(run.t[k + 1], run.effort[k + 1], run.phid[k + 1])
    return {"v_bar": float(np.sum(0.5 * (v[1:] + v[:-1])) * dt / span),
            "p_exact": float(run.work[k0:k1].sum() / span),
            "p_monitor": book.energy / span, "t0": k0 * dt, "t1": k1 * dt}


def applied_work_p_avg(run, period: float, cycle: int, total_mass: float, decimation: int = 20) -> float:
    """P_avg of the true gait cycle as the monitor computes it from /snake/applied_work (every
    ``decimation``-th period: cumulative exact work and the power at the stamp)."""
    book = EnergyBook(total_mass, period, energy_source="applied_work")
    cumulative = np.concatenate([[0.0], np.cumsum(run.work)])
    for k in range(0, len(run.t), decimation):
        book.add_applied_work(run.t[k], cumulative[k], float(run.effort[k] @ run.phid[k]))
    return book.energy_integral.completed[cycle - 1].value


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--periods", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0, 5.0], help="ms")
    parser.add_argument("--effort-periods", type=float, nargs="*", default=[0.05, 0.1, 0.25], help="ms (none: skip)")
    parser.add_argument("--integrators", nargs="+", default=["rosenbrock", "rk4"], choices=INTEGRATORS)
    parser.add_argument("--n", type=int, default=10, help="links (the paper's robot: 10)")
    parser.add_argument("--substeps", default="auto", help="substeps per period (default: the simulator's choice)")
    args = parser.parse_args()
    n = args.n
    model = SnakeModel(load_preset("paper", n=n))
    controller = GaitController(Gait.from_degrees(n, 20, 70, 20), JointPD.create(n - 1))
    ref = swim(model, controller, SwimOptions(rtol=1e-10, atol=1e-10, dense_output=True))
    period = controller.gait.period
    cycle = int(ref.metrics.time_to_distance // period)
    x0 = initial_state(model, controller)
    print(f"n = {n}, lateral undulation 20 deg / 70 deg/s / 20 deg; cycle {cycle} "
          f"(4 m reached at {ref.metrics.time_to_distance:.2f} s); errors relative to the continuous model")
    print(f"{'integrator':10s} {'mode':10s} {'dt [ms]':>8s} {'|lambda| dt':>11s} {'substeps':>8s} "
          f"{'v_bar err':>10s} {'P_avg err (exact work)':>22s} {'P_avg err (monitor)':>19s} "
          f"{'(applied work, 50 Hz)':>21s}")
    effort_periods = sorted(set(args.effort_periods + args.periods)) if args.effort_periods else []
    jobs = [(name, "impedance", p) for name in args.integrators for p in args.periods]
    jobs += [(name, "effort", p) for name in args.integrators for p in effort_periods]
    for name, mode, dt_ms in jobs:
        dt = dt_ms * 1e-3
        integrator = FixedStepIntegrator(model, integrator=name, mode=mode,
                                         substeps=args.substeps if args.substeps == "auto" else int(args.substeps))
        kd = controller.pd.kd
        ratio = integrator.effort_mode_stability(x0, dt, kd)
        substeps = integrator.substep_count(x0, dt, kd)
        head = f"{name:10s} {mode:10s} {dt_ms:8.2f} {ratio:11.2f} {substeps:8d}"
        try:
            run = run_sampled(model, controller, x0, dt, cycle * period + 0.05, integrator)
        except SimulationDiverged as exc:
            print(f"{head}  unstable: {str(exc)[:70]}")
            continue
        got = cycle_metrics(model, run, period, cycle, dt, model.params.total_mass)
        e = lambda t: ref.sol(t)[model.layout.energy]  # noqa: E731
        s = lambda t: ref.sol(t)[model.layout.distance]  # noqa: E731
        span = got["t1"] - got["t0"]
        p_ref = (e(got["t1"]) - e(got["t0"])) / span
        v_ref = (s(got["t1"]) - s(got["t0"])) / span
        rel = lambda a, b: f"{(a - b) / b:+.2e}"  # noqa: E731
        applied = applied_work_p_avg(run, period, cycle, model.params.total_mass)
        p_cycle = (e(cycle * period) - e((cycle - 1) * period)) / period  # the true cycle, not a sampled one
        print(f"{head} {rel(got['v_bar'], v_ref):>10s} {rel(got['p_exact'], p_ref):>22s} "
              f"{rel(got['p_monitor'], p_ref):>19s} {rel(applied, p_cycle):>21s}", flush=True)


if __name__ == "__main__":
    main()
