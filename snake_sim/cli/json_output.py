"""The command-line tools' output: JSON has no NaN or infinity, so they become null; a figure that
cannot be computed says why in text."""

from __future__ import annotations

import math
from typing import Any


def json_safe(obj: Any) -> Any:
    """``obj`` with every non-finite float (in nested dicts, lists and tuples too) replaced by None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def per_cycle(value: float | None, spec: str, unit: str, period: float | None) -> str:
    """A per-gait-cycle figure (v_bar, P_avg) as text: the number, or why there is none (a swim shorter
    than one gait cycle has no whole cycle to average over)."""
    if value is not None and math.isfinite(value):
        return f"{value:{spec}} {unit}".rstrip()
    cycle = f" {period:.3g} s" if period is not None and math.isfinite(period) else ""
    return f"n/a (shorter than one{cycle} gait cycle)"
