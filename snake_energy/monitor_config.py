"""The energy monitor node's parameters (SI, the names of its ROS parameters), without ROS."""

from __future__ import annotations

from dataclasses import dataclass

from snake_energy.monitor import COMMAND_WAIT, ENERGY_SOURCES
from snake_sim import defaults
from snake_sim.node_params import param

# The longest gait period the monitor accepts: a cycle longer than an hour is no gait.
MAX_GAIT_PERIOD = 3600.0


@dataclass(frozen=True)
class MonitorConfig:
    """The energy monitor node's parameters; each field is one ROS parameter."""
    preset: str = param(defaults.PRESET, "robot preset (its mass sets COT): a name in config/robots or a path "
                        "to a robot YAML file")
    n: int = param(defaults.N_LINKS, "number of links", low=2, high=defaults.MAX_LINKS)
    gait_period: float = param(defaults.GAIT_PERIOD, "gait period 2 pi / omega: P_avg and v_bar are averaged "
                               "over whole cycles of it (eq. 23)", "s", low=1e-3, high=MAX_GAIT_PERIOD)
    publish_decimation: int = param(10, "power and energy with every k-th joint state; path figures with every "
                                    "k-th guidance message", low=1)
    command_wait: int = param(COMMAND_WAIT, "joint states an interval waits for its /joint_command; -1: until "
                              "it arrives (lockstep: exact, independent of delivery order)", low=-1)
    energy_source: str = param("joint_states", "joint_states: eq. (22) from /joint_states and /joint_command "
                               "(any robot); applied_work: the simulator's exact /snake/applied_work",
                               choices=ENERGY_SOURCES)
    measured_energy: bool = param(False, "with energy_source applied_work: also integrate eq. (22) from the "
                                  "published /joint_states and /joint_command onto /snake/energy/energy_measured, "
                                  "what the robot's own (noisy, quantized) sensors would report")
