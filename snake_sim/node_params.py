"""A node's ROS parameters as a frozen dataclass: each field is one parameter with its default, unit,
description and range, so the node, its ``--help``, its ParameterDescriptors, the launcher and the docs
read one definition. ROS-free: the ROS side (:func:`snake_sim.ros.interface.declare_fields`) turns a
field into a declared parameter.

    @dataclass(frozen=True)
    class ControllerConfig:
        kp: float = param(200.0, "proportional joint gain (eq. 20)", "N m/rad", low=0, low_open=True)
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

INT64_MAX = 2**63 - 1  # rcl's IntegerRange holds int64


@dataclass(frozen=True)
class ParamInfo:
    """A parameter's declaration: description, unit, range or choices, and whether it changes at runtime."""
    description: str
    unit: str = ""
    low: float | None = None  # inclusive, unless low_open
    high: float | None = None  # inclusive
    low_open: bool = False
    choices: tuple[str, ...] = ()
    runtime: bool = False  # may change while the node runs (else read-only)
    per_joint: bool = False  # a number for every joint, or a list of one per joint

    def constraint(self) -> str:
        """The range as text, e.g. '> 0', '1 to 100', 'one of: a, b' ('' when any value goes)."""
        if self.choices:
            return "one of: " + ", ".join(self.choices)
        low = None if self.low is None else f"{self.low:g}"
        high = None if self.high is None else f"{self.high:g}"
        if low is not None and high is not None and not self.low_open:
            return f"{low} to {high}"
        parts = ([f"{'>' if self.low_open else '>='} {low}"] if low is not None else []) + (
            [f"<= {high}"] if high is not None else [])
        return ", ".join(parts)

    def bounds(self, kind: type) -> tuple[float, float] | tuple[int, int] | None:
        """The range as the inclusive (from, to) of rcl's FloatingPointRange (``kind`` float) or
        IntegerRange (int), so that rcl refuses what this declaration refuses; None without a bound.

        rcl's ranges are closed: an open lower bound becomes the next value above it (the next double,
        or the next integer), and a missing bound the type's extreme, so infinities stay refused."""
        if self.low is None and self.high is None:
            return None
        if kind is int:
            low = -INT64_MAX - 1 if self.low is None else math.floor(self.low) + 1 if self.low_open else math.ceil(
                self.low)
            return low, INT64_MAX if self.high is None else math.floor(self.high)
        low_f = -sys.float_info.max if self.low is None else (
            math.nextafter(self.low, math.inf) if self.low_open else float(self.low))
        return low_f, sys.float_info.max if self.high is None else float(self.high)

    def check(self, name: str, value: Any) -> None:
        """ValueError naming ``name`` if ``value`` is out of range (every element of a list)."""
        if self.choices:
            if value not in self.choices:
                raise ValueError(f"{name} must be {self.constraint()}; got {value!r}")
            return
        if self.low is None and self.high is None:
            return
        for v in (value if isinstance(value, list | tuple) else [value]):
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue  # the type is the caller's check
            below = self.low is not None and (v <= self.low if self.low_open else v < self.low)
            above = self.high is not None and v > self.high
            if not math.isfinite(v) or below or above:
                unit = f" {self.unit}" if self.unit else ""
                raise ValueError(f"{name} must be {self.constraint()}{unit}; got {value!r}")


def param(default: Any, description: str, unit: str = "", **info: Any) -> Any:
    """A config field that is a ROS parameter (see :class:`ParamInfo` for ``info``)."""
    return field(default=default, metadata={"param": ParamInfo(description, unit, **info)})


def same_as(config_class: type, name: str) -> Any:
    """A config field declared as field ``name`` of ``config_class`` is: one declaration for both (its
    default, description, unit, range and whether it changes at runtime)."""
    declared = {f.name: f for f in dataclasses.fields(config_class)}[name]
    return field(default=declared.default, metadata=declared.metadata)


def parameters(config_class: type) -> Iterator[tuple[dataclasses.Field, ParamInfo]]:
    """Each parameter field of a config dataclass with its :class:`ParamInfo`."""
    for f in dataclasses.fields(config_class):
        info = f.metadata.get("param")
        if info is not None:
            yield f, info


def check_ranges(config: Any) -> None:
    """ValueError naming the first field of ``config`` whose value is out of its declared range, or not a
    whole number where the field is declared ``int``."""
    for f, info in parameters(type(config)):
        value = getattr(config, f.name)
        if f.type in ("int", int) and (isinstance(value, bool) or not isinstance(value, int)):
            unit = f" of {info.unit}" if info.unit else ""
            raise ValueError(f"{f.name} must be a whole number{unit}, got {value!r}")
        info.check(f.name, value)


def runtime_names(config_class: type) -> tuple[str, ...]:
    """The names of the parameters that may change at runtime."""
    return tuple(f.name for f, info in parameters(config_class) if info.runtime)


def help_text(node: str, summary: str, config_class: type) -> str:
    """What ``<node> --help`` prints: how to set the parameters, then one block per parameter."""
    lines = [f"usage: {node} [--ros-args -p NAME:=VALUE ... --params-file FILE]", "", summary, "",
             "parameters (SI units; read-only ones are set at start-up):"]
    for f, info in parameters(config_class):
        default = list(f.default) if isinstance(f.default, tuple) else f.default
        facts = [f"default {default!r}"] + ([info.unit] if info.unit else []) + (
            [info.constraint()] if info.constraint() else []) + (["runtime" if info.runtime else "read-only"])
        lines += [f"  {f.name}  ({'; '.join(facts)})", f"      {info.description}"]
    return "\n".join(lines)
