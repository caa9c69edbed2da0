"""Study grids: one :class:`Case` per swim. Angles in degrees and omega in deg/s, as in the paper."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import yaml

from snake_control.guidance import GuidanceError, PathSpec
from snake_sim import defaults

NS = (5, 10, 20)
DELTAS = tuple(range(0, 95, 5))
GAITS = {"lateral_undulation": "lateral", "eel_like": "eel"}
FIG6_DELTA = {5: 35.0, 10: 15.0, 20: 15.0}  # the paper's delta for Figs. 6-7 (near delta_max)
PAPER_DELTA_MAX = {("lateral_undulation", 5): 30.0, ("lateral_undulation", 10): 20.0,
                   ("lateral_undulation", 20): 20.0, ("eel_like", 5): 40.0, ("eel_like", 10): 20.0,
                   ("eel_like", 20): 10.0}


class GridError(ValueError):
    """An impossible study definition."""


@dataclass(frozen=True)
class Case:
    """One swim of a study: robot, gait, distance, current and start."""
    study: str  # the figure (fig2 .. fig7, custom)
    n: int
    gait: str
    alpha: float  # deg
    omega: float  # deg/s
    delta: float  # deg
    gamma: float = 0.0
    distance: float = defaults.DISTANCE
    preset: str = defaults.PRESET
    feedforward: str = defaults.FEEDFORWARD
    initial_rates: str = "gait"
    variant: str = "baseline"
    current_x: float = 0.0  # m/s, a uniform current (the preset's when both are 0)
    current_y: float = 0.0
    path: str = ""  # a path file (docs/guidance.md): the swim follows it instead of swimming `distance`
    start_x: float = 0.0  # m, deg: the start of a path swim
    start_y: float = 0.0
    start_heading: float = 0.0

    def as_dict(self) -> dict:
        """The case as a CSV row's columns."""
        return asdict(self)


def _delta_sweep(study: str, gait: str, pairs: list[tuple[float, float]]) -> list[Case]:
    return [Case(study, n, gait, alpha, omega, float(delta)) for n in NS for alpha, omega in pairs for delta in DELTAS]


def figure_cases(name: str) -> list[Case]:
    """fig2/fig3: alpha 20, omega 30..150, delta sweep; fig4/fig5: omega 70, alpha 10..50, delta sweep;
    fig6/fig7: delta per n, omega 30..150, alpha 10..50. Even figures lateral undulation, odd eel-like."""
    gait = {"fig2": "lateral_undulation", "fig3": "eel_like", "fig4": "lateral_undulation",
            "fig5": "eel_like", "fig6": "lateral_undulation", "fig7": "eel_like"}.get(name)
    if gait is None:
        raise GridError(f"unknown figure {name!r}")
    if name in ("fig2", "fig3"):
        return _delta_sweep(name, gait, [(20.0, float(w)) for w in (30, 60, 90, 120, 150)])
    if name in ("fig4", "fig5"):
        return _delta_sweep(name, gait, [(float(a), 70.0) for a in (10, 20, 30, 40, 50)])
    return [Case(name, n, gait, float(a), float(w), FIG6_DELTA[n]) for n in NS for a in (10, 20, 30, 40, 50)
            for w in range(30, 151, 20)]


FIGURES = ("fig2", "fig3", "fig4", "fig5", "fig6", "fig7")


def study_cases(name: str, custom: Path | None = None) -> list[Case]:
    """The swims of study ``name`` (a figure, all, or the custom grid file)."""
    if name == "all":
        return [c for f in FIGURES for c in figure_cases(f)]
    if name == "custom":
        if custom is None:
            raise GridError("the custom study needs --grid FILE.yaml")
        return custom_cases(custom)
    return figure_cases(name)


def custom_cases(path: Path) -> list[Case]:
    """A YAML grid: lists (or scalars) for n, gait, alpha, omega, delta, gamma, distance, preset,
    current_x, current_y, path (a path file, relative to the grid file), start_x, start_y, start_heading,
    ...: the cartesian product of every key."""
    try:
        spec = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError, UnicodeDecodeError) as exc:  # a binary file is no grid either
        raise GridError(f"cannot read {path}: {exc}") from None
    if not isinstance(spec, dict):
        raise GridError(f"{path}: expected a mapping of parameter names to values")
    fields = set(Case.__dataclass_fields__) - {"study", "variant"}
    unknown = set(spec) - fields
    if unknown:
        raise GridError(f"{path}: unknown keys {sorted(unknown)}; allowed: {sorted(fields)}")
    base = {"n": [defaults.N_LINKS], "gait": [defaults.GAIT], "alpha": [defaults.ALPHA_DEG],
            "omega": [defaults.OMEGA_DEG_S], "delta": [defaults.DELTA_DEG]}
    axes = {k: (v if isinstance(v, list) else [v]) for k, v in {**base, **spec}.items()}
    cases = [Case("custom", defaults.N_LINKS, defaults.GAIT, defaults.ALPHA_DEG, defaults.OMEGA_DEG_S,
                  defaults.DELTA_DEG)]
    for key, values in axes.items():
        if not values:
            raise GridError(f"{path}: {key} has no values")
        cases = [replace(c, **{key: v}) for c in cases for v in values]
    cases = [replace(c, path=str((Path(path).parent / c.path).resolve())) if c.path else c for c in cases]
    for c in cases:
        validate(c)
    return cases


def validate(c: Case) -> None:
    """GridError naming the first impossible value of case ``c``."""
    for key in ("alpha", "omega", "delta", "gamma", "distance", "current_x", "current_y", "start_x", "start_y",
                "start_heading"):
        value = getattr(c, key)
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise GridError(f"{key} must be a finite number, got {value!r}")
    if isinstance(c.n, bool) or not isinstance(c.n, int) or c.n not in range(2, 101):
        raise GridError(f"n must be an integer in 2..100, got {c.n!r}")
    if c.gait not in GAITS:
        raise GridError(f"gait must be one of {sorted(GAITS)}, got {c.gait!r}")
    if not c.omega > 0 or not c.distance > 0:
        raise GridError(f"omega and distance must be > 0, got {c.omega}, {c.distance}")
    if c.path:

        try:
            PathSpec.from_mapping(yaml.safe_load(Path(c.path).read_text()))
        except (OSError, yaml.YAMLError, GuidanceError) as exc:
            raise GridError(f"path {c.path}: {exc}") from None


# Readings of the paper that a user may want to compare (docs/study.md): each reruns the delta sweeps
# with one change, or (metric readings) re-reads the baseline swims.
SIMULATED_VARIANTS: dict[str, dict[str, Any]] = {
    "link_length_0.14": {"preset": "paper_literal"},
    "feedforward_velocity": {"feedforward": "velocity"},
    "feedforward_none": {"feedforward": "none"},
    "initial_rates_zero": {"initial_rates": "zero"},
}
VARIANT_OMEGAS = (30.0, 90.0, 150.0)
VARIANT_MAX_DELTA = 60.0  # every delta_max, the paper's and ours, is <= 50; larger delta swim slowly and cost most


def variant_cases(base: list[Case]) -> list[Case]:
    """The delta sweeps of ``base`` (fig2/fig3 rows) at VARIANT_OMEGAS up to VARIANT_MAX_DELTA, once per
    simulated variant."""
    sweeps = [c for c in base if c.study in ("fig2", "fig3") and c.omega in VARIANT_OMEGAS
              and c.delta <= VARIANT_MAX_DELTA]
    return [replace(c, variant=name, **change) for name, change in SIMULATED_VARIANTS.items() for c in sweeps]
