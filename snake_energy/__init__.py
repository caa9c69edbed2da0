"""How much it costs to swim: joint power, energy, P_avg and COT (eqs. 22-24), the swims that measure
them (continuous-time reference and compiled fast path), the energy monitor, bag analysis, the
paper's study and the ``swim`` launcher of the node suite.

The names a researcher needs are importable from here (loaded on first use; the swim functions
themselves are ``snake_energy.experiments.swim.swim`` and ``snake_energy.experiments.fast_swim.fast_swim``)::

    from snake_energy import simulate_swim
    result = simulate_swim(n=10, gait="eel_like", alpha=30, omega=90, delta=20, distance=2.0)
    result.metrics.cot, result.position    # COT (eq. 24); CM trajectory, m
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "simulate_swim": "experiments.swim", "SwimOptions": "experiments.swim", "SwimResult": "experiments.swim",
        "SwimError": "experiments.swim",
    "SwimMetrics": "metrics", "joint_power": "metrics", "cost_of_transportation": "metrics", "EnergyBook": "monitor",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
