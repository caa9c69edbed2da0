"""Time a 40 s n = 10 lateral-undulation swim: the project's engine vs the plain reference path.

Engine: scipy Radau on the Newton-Euler right-hand side with cached constant matrices and a
Jacobian that skips the non-feeding integrator states. Reference: scipy Radau on eqs. (10)-(17)
written straightforwardly (matrices rebuilt per call) with scipy's own finite-difference Jacobian.
Prints both wall times and their ratio. Not a test: speed targets live here.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
from scipy.integrate import solve_ivp

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.pd import JointPD
from snake_energy.experiments.swim import SwimOptions, closed_loop_rhs, initial_state, swim
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset


def main() -> None:
    n, duration = 10, 40.0
    model = SnakeModel(load_preset("paper", n=n))
    ctrl = GaitController(Gait.from_degrees(n, 20, 70, 20), JointPD.create(n - 1))
    opts = SwimOptions(distance=1e6, t_max=duration)

    t0 = time.perf_counter()
    engine = swim(model, ctrl, opts)
    t_engine = time.perf_counter() - t0

    y0 = np.append(initial_state(model, ctrl), [0.0, 0.0])
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # scipy num_jac overflow on the zero columns
        ref = solve_ivp(closed_loop_rhs(model, ctrl, "closed_form"), (0.0, duration), y0, method="Radau",
                        rtol=1e-4, atol=1e-4)
    t_ref = time.perf_counter() - t0
    energy = model.layout.energy
    diff = abs(engine.y[energy, -1] - ref.y[energy, -1]) / abs(ref.y[energy, -1])
    print(f"40 s swim, n = {n}, lateral undulation, Radau rtol = atol = 1e-4")
    print(f"  engine    (Newton-Euler, cached matrices): {t_engine:7.3f} s  ({engine.nfev} rhs calls)")
    print(f"  reference (closed form, plain numpy):      {t_ref:7.3f} s  ({ref.nfev} rhs calls)")
    print(f"  ratio reference / engine:                  {t_ref / t_engine:7.2f}x")
    print(f"  energy difference engine vs reference:     {diff:.2e} (relative)")


if __name__ == "__main__":
    main()
