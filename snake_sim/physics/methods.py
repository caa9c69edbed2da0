"""The fixed-step methods' names and constants: one home for the numpy steppers
(:mod:`snake_sim.physics.fixed_step`) and their numba twins (:mod:`snake_sim.physics.fast`), which import this and
not each other."""

from __future__ import annotations

import math

COMMAND_MODES = ("impedance", "effort")
INTEGRATORS = ("rosenbrock", "rk4", "stable_pd")
RK4_STABILITY_LIMIT = 2.785  # |lambda h| on the real axis
# s: three substeps per 1 ms period keep v_bar and P_avg within 1e-4 of the continuous model
# (benchmarks/fidelity_table.py)
ROSENBROCK_MAX_SUBSTEP = 0.34e-3
ROSENBROCK_GAMMA = 1.0 + 1.0 / math.sqrt(2.0)  # the W-method's L-stable gamma
# |lambda| h of the servo's fastest mode up to which the W-method's joint work stays within about 1e-3
# of the continuous model: stable at any |lambda| h, its error grows with it (the paper's gains give
# 5.6; docs/ros.md). Stiffer gains get more substeps, and gains that would need more than
# MAX_SUBSTEPS are refused.
ROSENBROCK_STIFFNESS_LIMIT = 20.0
MAX_SUBSTEPS = 1000  # per period: more would stall the simulator (rk4 with very stiff gains)
