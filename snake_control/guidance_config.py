"""The guidance node's parameters (SI, the names of its ROS parameters), without ROS."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import yaml

from snake_control.guidance import GUIDANCE_LAWS, PathSpec
from snake_sim.node_params import param

DEFAULTS = PathSpec(waypoints=((0.0, 0.0), (1.0, 0.0)))
MAX_WAYPOINTS = 10000  # a longer path belongs in a path file, not a parameter


@dataclass(frozen=True)
class GuidanceConfig:
    """The guidance node's parameters; each field is one ROS parameter."""
    path_file: str = param("", "path YAML (docs/guidance.md); its values win over the ones below")
    waypoints: Sequence[float] = param((0.0, 0.0, 1.0, 0.0), "waypoints [x0, y0, x1, y1, ...]", "m")
    guidance: str = param(DEFAULTS.guidance, "guidance law: LOS or integral LOS", choices=GUIDANCE_LAWS)
    lookahead: float = param(DEFAULTS.lookahead, "LOS lookahead distance Delta", "m", low=0, low_open=True)
    sigma: float = param(DEFAULTS.sigma, "ILOS integral gain sigma", low=0)
    acceptance_radius: float = param(DEFAULTS.acceptance_radius, "distance at which a waypoint counts as reached",
                                     "m", low=0, low_open=True)
    heading_gain: float = param(DEFAULTS.heading_gain, "heading controller gain k_theta: joint offset per "
                                "heading error", "rad/rad", low=0, low_open=True)
    max_offset: float = param(DEFAULTS.max_offset, "largest joint offset phi_0 it commands", "rad", low=0,
                              low_open=True, high=math.pi / 4)
    max_rate: float = param(DEFAULTS.max_rate, "largest rate of change of phi_0", "rad/s", low=0, low_open=True)
    pause_on_complete: bool = param(False, "pause the simulator at the odometry that completes the path (swim "
                                    "--path sets it)")

    def path(self) -> PathSpec:
        """The path these parameters (or their path file) describe; GuidanceError or ValueError if impossible."""

        if self.path_file:
            return PathSpec.from_mapping(yaml.safe_load(Path(self.path_file).read_text()))
        flat = list(self.waypoints)
        if len(flat) < 4 or len(flat) % 2 or len(flat) > 2 * MAX_WAYPOINTS:
            raise ValueError(f"waypoints must be [x0, y0, x1, y1, ...] (m, 2 to {MAX_WAYPOINTS} points), "
                             f"got {len(flat)} numbers")
        return PathSpec(waypoints=tuple(zip(flat[::2], flat[1::2], strict=True)), guidance=self.guidance,
                        lookahead=self.lookahead, sigma=self.sigma, acceptance_radius=self.acceptance_radius,
                        heading_gain=self.heading_gain, max_offset=self.max_offset, max_rate=self.max_rate)
