"""Compile ahead of the first use: ``python -m snake_energy.warm_up`` (the bootstrap runs it).

numba compiles each ``cache=True`` function on its first call and keeps the machine code next to the
source (``__pycache__/*.nbi``, ``*.nbc``); matplotlib builds its font cache on its first import. Both
would otherwise land on a user's first study, first swim or first test run. This runs each compiled
entry point once on a tiny case, in two processes (the two halves take about as long), so the first
real run takes what the second does.
"""

from __future__ import annotations

import sys
import time
from concurrent.futures import ProcessPoolExecutor

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.pd import JointPD
from snake_energy.experiments.swim import SwimOptions
from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset


def continuous_swims() -> str:
    """The study's compiled closed loop (snake_energy.experiments.fast_swim), with both of its methods."""
    from snake_energy.experiments.fast_swim import fast_swim  # costly: numba

    for current in (None, (0.02, 0.01)):
        model = SnakeModel(load_preset("paper", n=3, current=current))
        controller = GaitController(Gait.from_degrees(3, 20.0, 70.0, 20.0), JointPD.create(2))
        for method in ("Radau", "TR-BDF2"):
            fast_swim(model, controller, SwimOptions(distance=0.01, t_max=0.2, method=method, extrapolate=True))
    return "continuous swims"


def fixed_step_and_plots() -> str:
    """The simulator's compiled periods (snake_sim.physics.fast: rosenbrock and rk4) and matplotlib's font cache."""
    import matplotlib  # costly: matplotlib


    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # costly: matplotlib

    plt.figure().text(0.5, 0.5, "warm")
    plt.close("all")
    controller = GaitController(Gait.from_degrees(3, 20.0, 70.0, 20.0), JointPD.create(2))
    for integrator in ("rosenbrock", "rk4"):
        session = SimulatorConfig(n=3, integrator=integrator).session()
        for _ in range(2):
            session.step(controller.command(session.t, *session.joints()))
    return "fixed-step periods and plots"


def main() -> int:
    """Compile in two processes; the exit code."""
    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        done = [f.result() for f in [pool.submit(continuous_swims), pool.submit(fixed_step_and_plots)]]
    print(f"warm-up: compiled {' and '.join(done)} in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
