"""The robot and its water: parameters and presets, the model (paper eqs. 1-18), the fixed-step joint
servo integration, the stepping session, the shared ROS interface, the simulator node and the bags.

The few names a researcher needs are importable from here (loaded on first use, so that importing
``snake_sim.bag`` or a node stays cheap); everything else lives in its module::

    from snake_sim import load_preset, SnakeModel
    model = SnakeModel(load_preset("paper", n=10, current=(0.1, 0.0)))
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "RobotParams": "robot.params", "Geometry": "robot.params", "load_preset": "robot.params",
        "preset_names": "robot.params",
    "params_from_geometry": "robot.params", "SnakeModel": "physics.model", "StateLayout": "robot.state",
    "JointCommand": "physics.servo", "FixedStepIntegrator": "physics.fixed_step",
        "SimulationDiverged": "physics.fixed_step",
    "SimulationSession": "engine.session", "run_sampled": "engine.sampled",
        "SimulatorConfig": "engine.simulator_config",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
