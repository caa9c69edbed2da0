"""Robot and fluid parameters of the underwater snake robot (paper Section II, Table I, IV-A).

Models are data: presets live as YAML files in ``config/robots/`` and are loaded by name.
"""

from __future__ import annotations

import copy
import functools
import math
import os
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import yaml


class ParameterError(ValueError):
    """An impossible or malformed robot parameter."""


@dataclass(frozen=True)
class RobotParams:
    """Planar n-link robot in a fluid.

    l is the HALF length of a link (links are 2l long). J defaults (NaN or None) to m l^2 / 3.
    c_t, c_n: tangential / normal drag coefficients, used by both the linear (eq. 6) and the
    quadratic (eq. 7) drag, as in the paper. mu_n: added mass (eq. 5). lambda1..3: fluid torque
    coefficients (eq. 9). current = (V_x, V_y), constant, inertial frame.
    """

    n: int
    l: float  # noqa: E741 - the paper's symbol
    m: float
    c_t: float
    c_n: float
    mu_n: float
    lambda1: float
    lambda2: float
    lambda3: float
    J: float = math.nan  # NaN (or None): m l^2 / 3
    current: tuple[float, float] = (0.0, 0.0)
    name: str = "custom"
    # The joint modules' limits (the robot file's joint_limits; inf: none): the motor's torque and its
    # no-load speed (servo.motor_torque), and the mechanical stop at +-angle_limit (servo.stop_torque),
    # ten times the paper's kp stiff so that a servo cannot push a joint far into it, and about critically
    # damped on one of the paper's links.
    effort_limit: float = math.inf  # N m
    velocity_limit: float = math.inf  # rad/s
    angle_limit: float = math.inf  # rad
    stop_stiffness: float = 2000.0  # N m / rad
    stop_damping: float = 5.0  # N m s / rad

    def __post_init__(self) -> None:
        if isinstance(self.n, bool) or not isinstance(self.n, int | float) or self.n != int(self.n):
            raise ParameterError(f"n must be an integer number of links, got {self.n!r}")
        object.__setattr__(self, "n", int(self.n))
        if self.n < 2:
            raise ParameterError(f"n must be >= 2 (a snake needs at least one joint), got {self.n}")
        for key in ("l", "m", "c_t", "c_n", "mu_n", "lambda1", "lambda2", "lambda3"):
            object.__setattr__(self, key, _finite_float(key, getattr(self, key)))
        for key in ("l", "m"):
            if getattr(self, key) <= 0.0:
                raise ParameterError(f"{key} must be > 0, got {getattr(self, key)}")
        for key in ("c_t", "c_n", "mu_n", "lambda1", "lambda2", "lambda3"):
            if getattr(self, key) < 0.0:
                raise ParameterError(f"{key} must be >= 0 (a fluid coefficient), got {getattr(self, key)}")
        if self.J is None or (isinstance(self.J, float) and math.isnan(self.J)):
            object.__setattr__(self, "J", self.m * self.l**2 / 3.0)
        else:
            object.__setattr__(self, "J", _finite_float("J", self.J))
            if self.J <= 0.0:
                raise ParameterError(f"J must be > 0, got {self.J}")
        try:
            vx, vy = self.current
        except (TypeError, ValueError):
            raise ParameterError(f"current must be a pair (V_x, V_y), got {self.current!r}") from None
        object.__setattr__(self, "current", (_finite_float("current V_x", vx), _finite_float("current V_y", vy)))
        for key, what in (("effort_limit", "joint effort limit"), ("velocity_limit", "joint velocity limit"),
                          ("angle_limit", "joint angle limit"), ("stop_stiffness", "joint stop stiffness")):
            object.__setattr__(self, key, _positive_limit(what, getattr(self, key)))
        damping = _number("joint stop damping", self.stop_damping)
        if not (math.isfinite(damping) and damping >= 0):
            raise ParameterError(f"joint stop damping must be >= 0 N m s/rad, got {self.stop_damping!r}")
        object.__setattr__(self, "stop_damping", damping)
        if math.isfinite(self.angle_limit) and not self.angle_limit < math.pi:
            raise ParameterError(f"joint angle limit must be < pi rad (a link cannot turn through its neighbour), "
                                 f"got {self.angle_limit!r}")

    @property
    def joints_limited(self) -> bool:
        """Whether any joint limit is set (the continuous engines model none)."""
        return not all(math.isinf(v) for v in (self.effort_limit, self.velocity_limit, self.angle_limit))

    @property
    def total_mass(self) -> float:
        """n m, the mass in the cost of transportation (eq. 24)."""
        return self.n * self.m

    def with_current(self, vx: float, vy: float) -> RobotParams:
        """The same robot in the current (V_x, V_y), m/s."""
        return replace(self, current=(vx, vy))

    def with_links(self, n: int) -> RobotParams:
        """The same robot with n links."""
        return replace(self, n=n)

    def to_dict(self) -> dict[str, Any]:
        """The parameters as a YAML-ready mapping."""
        d = asdict(self)
        d["current"] = list(self.current)
        return d


def _number(what: str, value: Any) -> float:
    """A robot file's number as a float (a YAML true is no number); ParameterError naming ``what``."""
    if isinstance(value, bool):
        raise ParameterError(f"{what} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{what} must be a number, got {value!r}") from None


def _positive_limit(what: str, value: Any) -> float:
    """A limit from a robot file: a number > 0, inf meaning none."""
    limit = _number(what, value)
    if not limit > 0:  # NaN fails too
        raise ParameterError(f"{what} must be > 0, got {value!r}")
    return limit


def _finite_float(key: str, value: Any) -> float:
    x = _number(key, value)
    if not math.isfinite(x):
        raise ParameterError(f"{key} must be finite, got {value!r}")
    return x


@dataclass(frozen=True)
class Geometry:
    """Elliptic-section links in a fluid; the standard coefficient formulas (see docs/model.md)."""

    l: float  # noqa: E741 - half link length
    a: float = 0.03  # semi-axis across the link, m
    b: float = 0.05  # semi-axis, m
    rho: float = 1000.0
    C_f: float = 0.03
    C_D: float = 2.0
    C_A: float = 1.0
    C_M: float = 1.0

    def __post_init__(self) -> None:
        for key in ("l", "a", "b", "rho", "C_f", "C_D", "C_A", "C_M"):
            object.__setattr__(self, key, _finite_float(key, getattr(self, key)))
        for key in ("l", "a", "b", "rho"):
            if getattr(self, key) <= 0.0:
                raise ParameterError(f"{key} must be > 0, got {getattr(self, key)}")
        for key in ("C_f", "C_D", "C_A", "C_M"):
            if getattr(self, key) < 0.0:
                raise ParameterError(f"{key} must be >= 0, got {getattr(self, key)}")


def params_from_geometry(
    n: int, geometry: Geometry, current: tuple[float, float] = (0.0, 0.0), name: str = "geometry"
) -> RobotParams:
    """Coefficients of a neutrally buoyant robot with elliptic links of length 2l."""
    g = geometry
    length = 2.0 * g.l
    return RobotParams(
        n=n,
        l=g.l,
        m=g.rho * math.pi * g.a * g.b * length,
        c_t=0.5 * g.rho * math.pi * g.C_f * (g.a + g.b) / 2.0 * length,
        c_n=0.5 * g.rho * g.C_D * (2.0 * g.a) * length,
        mu_n=g.rho * math.pi * g.C_A * g.a**2 * length,
        lambda1=g.rho * math.pi * g.C_M * (g.a**2 - g.b**2) ** 2 * g.l**3 / 12.0,
        lambda2=g.rho * math.pi * g.C_f * (g.a + g.b) * g.l**3 / 6.0,
        lambda3=g.rho * math.pi * g.C_f * (g.a + g.b) * g.l**4 / 8.0,
        current=current,
        name=name,
    )


# ---------------------------------------------------------------------------------------------
# Presets (YAML files in config/robots)

_COEFFICIENT_KEYS = ("l", "m", "c_t", "c_n", "mu_n", "lambda1", "lambda2", "lambda3", "J")


def config_dir() -> Path:
    """The project's ``config/`` folder: source tree, colcon/pip install share dir, or $UNDERWATER_SNAKE_CONFIG."""
    candidates: list[Path] = []
    if os.environ.get("UNDERWATER_SNAKE_CONFIG"):
        candidates.append(Path(os.environ["UNDERWATER_SNAKE_CONFIG"]))
    package = Path(__file__).resolve().parents[1]  # this file is snake_sim/robot/params.py
    candidates.append(package.parent / "config")
    candidates.append(Path(sys.prefix) / "share" / "underwater_snake" / "config")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / "underwater_snake" / "config")
    # An installed package sits in <prefix>/lib/pythonX.Y/site-packages/snake_sim/.
    parents = package.parents
    if len(parents) > 3:
        candidates.append(parents[3] / "share" / "underwater_snake" / "config")
    for c in candidates:
        if (c / "robots").is_dir():
            return c
    raise FileNotFoundError("cannot find the underwater_snake config/ folder; set UNDERWATER_SNAKE_CONFIG")


def preset_names() -> list[str]:
    """The robot presets in config/robots."""
    return sorted(p.stem for p in (config_dir() / "robots").glob("*.yaml"))


def is_robot_file(name: str) -> bool:
    """Whether a preset argument names a file rather than a preset in config/robots."""
    return name.endswith((".yaml", ".yml")) or "/" in name


@functools.lru_cache(maxsize=64)
def _preset_file(path: str, _mtime_ns: int) -> Any:
    """A preset file's YAML, parsed once per version of the file (a study loads it per swim)."""
    return yaml.safe_load(Path(path).read_text()) or {}


def load_preset(name: str, n: int | None = None, current: tuple[float, float] | None = None) -> RobotParams:
    """Load a robot: ``name`` is a preset (``config/robots/<name>.yaml``) or a path to a robot YAML file
    (anything ending in .yaml / .yml or holding a /); optionally override n and the current."""
    if is_robot_file(name):
        path = Path(name).expanduser()
        if not path.is_file():
            raise ParameterError(f"robot file not found: {path}")
        name = path.stem
    else:
        path = config_dir() / "robots" / f"{name}.yaml"
        if not path.is_file():
            raise ParameterError(f"unknown robot preset {name!r}; available: {', '.join(preset_names())}, "
                                 "or give a path to a robot YAML file")
    try:
        data = copy.deepcopy(_preset_file(str(path), path.stat().st_mtime_ns))
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"cannot read robot file {path}: {exc}") from None
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise ParameterError(f"{path} is not valid YAML{at}: {getattr(exc, 'problem', None) or exc}") from None
    try:
        return params_from_mapping(data, n=n, current=current, name=name)
    except ParameterError as exc:
        raise ParameterError(f"{path}: {exc}") from None


def params_from_mapping(
    data: Mapping[str, Any], n: int | None = None, current: tuple[float, float] | None = None, name: str = "custom"
) -> RobotParams:
    """Robot from a mapping with either ``coefficients:`` or ``geometry:`` (plus n, current)."""
    if not isinstance(data, Mapping):
        raise ParameterError(f"robot description must be a mapping, got {type(data).__name__}")
    unknown = set(data) - {"n", "current", "coefficients", "geometry", "description", "joint_limits"}
    if unknown:
        raise ParameterError(f"unknown robot keys: {sorted(unknown)}")
    limits = data.get("joint_limits") or {}
    if not isinstance(limits, Mapping) or set(limits) - set(JOINT_LIMIT_KEYS):
        raise ParameterError(f"joint_limits must be a mapping with any of {', '.join(JOINT_LIMIT_KEYS)}, "
                             f"got {limits!r}")
    robot = _robot_from_sections(data, n, current, name)
    return replace(robot, **{JOINT_LIMIT_KEYS[key]: value for key, value in limits.items()})


# The robot file's joint_limits keys (ros2_control's joint_limits names, position symmetric) and their fields.
JOINT_LIMIT_KEYS = {"effort": "effort_limit", "velocity": "velocity_limit", "position": "angle_limit",
                    "stop_stiffness": "stop_stiffness", "stop_damping": "stop_damping"}


def _robot_from_sections(data: Mapping[str, Any], n: int | None, current: tuple[float, float] | None,
                         name: str) -> RobotParams:
    n_links = n if n is not None else data.get("n", 10)
    cur = current if current is not None else data.get("current", (0.0, 0.0))
    if not isinstance(cur, list | tuple):
        raise ParameterError(f"current must be a pair [V_x, V_y], got {cur!r}")
    cur = tuple(cur)
    has_c, has_g = "coefficients" in data, "geometry" in data
    if has_c == has_g:
        raise ParameterError("robot description needs exactly one of 'coefficients' or 'geometry'")
    section = data["coefficients" if has_c else "geometry"]
    if not isinstance(section, Mapping):
        raise ParameterError(f"'{'coefficients' if has_c else 'geometry'}' must be a mapping of names to numbers, "
                             f"got {section!r}")
    if has_c:
        coeffs = dict(section)
        bad = set(coeffs) - set(_COEFFICIENT_KEYS)
        if bad:
            raise ParameterError(f"unknown coefficient keys: {sorted(bad)}")
        missing = [k for k in _COEFFICIENT_KEYS if k != "J" and k not in coeffs]
        if missing:
            raise ParameterError(f"missing coefficients: {', '.join(missing)}")
        return RobotParams(n=n_links, current=cur, name=name, **coeffs)
    geo = dict(section)
    try:
        geometry = Geometry(**geo)
    except TypeError as exc:
        raise ParameterError(f"bad geometry keys: {exc}") from None
    return params_from_geometry(n_links, geometry, current=cur, name=name)


def float_list(value, name: str) -> list[float] | float:
    """A parameter that may be a number or a list of numbers, as floats (a scalar stays a scalar)."""
    scalar = isinstance(value, int | float) and not isinstance(value, bool)
    if scalar:
        value = [value]
    try:
        out = [float(v) for v in value]
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or a list of numbers, got {value!r}") from None
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be finite, got {out}")
    return out[0] if scalar else out
