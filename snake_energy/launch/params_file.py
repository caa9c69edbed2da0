"""What the swim reads from a ROS params file: each node's parameters (the ``/**`` wildcard merged with
its own section), the names no node declares, and the facts the plan derives from them (the gait
period, the mode, the odometry period, the initial state the three nodes must agree on). Pure."""

from __future__ import annotations

import difflib
import re
from pathlib import Path

import yaml

from snake_control.controller_config import ControllerConfig
from snake_control.gait import Gait, gait_from_parameters
from snake_control.guidance_config import GuidanceConfig
from snake_energy.launch.errors import LaunchError
from snake_energy.monitor import COMMAND_WAIT
from snake_energy.monitor_config import MonitorConfig
from snake_sim import defaults
from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.node_params import parameters


class RclLoader(yaml.SafeLoader):
    """YAML read as rcl reads a params file: ``1e9`` and ``1.0e9`` are numbers (YAML 1.1, PyYAML's default,
    makes them strings and wants ``1.0e+9``)."""


RclLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"), list("-+0123456789."))


def read_params_file(params_file: Path) -> object:
    """The params file as YAML, read as rcl reads it (exponents without a dot are floats)."""
    return yaml.load(params_file.read_text(), Loader=RclLoader)  # noqa: S506 - a SafeLoader subclass


def node_parameters(params_file: Path, node: str) -> dict:
    """The parameters a node gets from the file: the ``/**`` wildcard merged with its own section."""
    try:
        data = read_params_file(params_file) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise LaunchError(f"{params_file}: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise LaunchError(f"{params_file}: expected a mapping of node names")
    out: dict = {}
    for key in ("/**", node, f"/{node}"):
        section = data.get(key) or {}
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters") or {}, dict):
            raise LaunchError(f"{params_file}: {key}: expected a mapping with ros__parameters")
        out.update(section.get("ros__parameters") or {})
    return out


ROS_BUILTIN_PARAMETERS = {"use_sim_time", "start_type_description_service"}  # every rclpy node declares these


def node_configs() -> dict[str, type]:
    """Each node's config dataclass, by node name."""
    return {"simulator": SimulatorConfig, "controller": ControllerConfig, "energy_monitor": MonitorConfig,
            "guidance": GuidanceConfig}


def unknown_parameters(params_file: Path) -> list[str]:
    """One warning per key of the params file that no node of the suite declares, naming the closest
    known one: rcl ignores such a key silently, so a misspelling would go unnoticed."""


    data = read_params_file(params_file) or {}
    if not isinstance(data, dict):
        raise LaunchError(f"{params_file}: not a ROS params file (a mapping of node names)")
    known = {node: {f.name for f, _ in parameters(config)} | ROS_BUILTIN_PARAMETERS
             for node, config in node_configs().items()}
    everyone = set().union(*known.values())
    out = []
    for section, content in data.items():
        node = str(section).lstrip("/")
        names = everyone if node == "**" else known.get(node)
        if names is None or not isinstance(content, dict):
            continue
        for key in (content.get("ros__parameters") or {}):
            if key not in names:
                close = difflib.get_close_matches(str(key), sorted(names), n=1)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                out.append(f"{params_file}: {section}: unknown parameter {key!r}{hint}; it is ignored")
    return out


def simulator_mode(params_file: Path) -> str:
    """The simulator's timing mode in the params file."""
    return str(node_parameters(params_file, "simulator").get("mode", SimulatorConfig.mode))


def external_controller_topics(params_file: Path) -> tuple[str, str] | None:
    """The simulator's (commands, states) topics when it takes ros2_control's topic-based commands (a
    controller from outside the swim drives it), else None (the suite's controller node does)."""
    sim = node_parameters(params_file, "simulator")
    if str(sim.get("hardware_interface", SimulatorConfig.hardware_interface)) != "topic_based":
        return None
    return (str(sim.get("joint_commands_topic", SimulatorConfig.joint_commands_topic)),
            str(sim.get("joint_states_topic", SimulatorConfig.joint_states_topic)))


def monitor_energy_source(params_file: Path) -> str:
    """``applied_work`` (the simulator's exact work; the monitor then takes no 1 kHz stream) unless the
    params file chooses otherwise: swim always runs our simulator, which publishes it."""
    return str(node_parameters(params_file, "energy_monitor").get("energy_source", "applied_work"))


def odometry_period(params_file: Path) -> float:
    """s between the simulator's /snake/odom messages (what the guidance answers)."""
    sim = node_parameters(params_file, "simulator")
    return int(sim.get("publish_decimation", SimulatorConfig.publish_decimation)) * float(
        sim.get("control_period", SimulatorConfig.control_period))


def monitor_command_wait(mode: str) -> int:
    """-1 (wait for every command: exact and independent of delivery timing) in lockstep; the bounded
    wait in real time, where some states get no command of their own."""

    return -1 if mode == "lockstep" else COMMAND_WAIT


def gait_period(params_file: Path) -> tuple[float, Gait]:
    """The controller's gait period (s) and gait, from the params file."""
    c = node_parameters(params_file, "controller")
    n = int(c.get("n", defaults.N_LINKS))
    gait = gait_from_parameters(n, {"gait": defaults.GAIT, "alpha": defaults.ALPHA, "omega": defaults.OMEGA,
                                    "delta": defaults.DELTA, "gamma": defaults.GAMMA, **c})
    return gait.period, gait


def derived_overrides(params_file: Path, distance: float, mode: str | None = None) -> dict[str, list[str]]:
    """-p overrides computed from the gait so that the three nodes agree (initial state, cycle length), and
    the timing mode when one is given (else the file's)."""
    period, gait = gait_period(params_file)
    phi0, phid0, _ = gait.reference(0.0)
    fmt = lambda v: "[" + ",".join(repr(float(a)) for a in v) + "]"  # noqa: E731
    mode = mode or simulator_mode(params_file)
    return {
        "simulator": [f"initial_joint_positions:={fmt(phi0)}", f"initial_joint_velocities:={fmt(phid0)}",
                      f"stop_distance:={distance!r}", f"mode:={mode}"],
        # No use_sim_time: both work from message stamps, and each would take /clock at 1 kHz for nothing.
        "controller": [],
        "energy_monitor": [f"gait_period:={period!r}", f"command_wait:={monitor_command_wait(mode)}",
                           f"energy_source:={monitor_energy_source(params_file)}"],
    }
