"""What the study's rows say: delta_max per (gait, n, omega), the paper's Properties 1-6 as checks."""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from dataclasses import dataclass

from snake_energy.experiments.study.grid import PAPER_DELTA_MAX

REL_TOL = 1e-3  # changes smaller than this (relative) count as flat: numerical noise at the solver tolerance
# ... and below these absolute sizes (a robot that does not move forward has v_bar ~ 1e-10 of either sign).
ABS_TOL = {"v_bar": 1e-5, "v_distance": 1e-5, "p_avg": 1e-6, "cot": 1e-6}


def group(rows: list[dict], by: tuple[str, ...], x: str, y: str) -> dict[tuple, list[tuple[float, float]]]:
    """{key: [(x, y), ...] sorted by x} over rows with a finite y."""
    out: dict[tuple, list[tuple[float, float]]] = defaultdict(list)
    for r in rows:
        value = r.get(y)
        if value is None or not math.isfinite(value):
            continue
        out[tuple(r[k] for k in by)].append((float(r[x]), float(value)))
    return {k: sorted(v) for k, v in out.items()}


def delta_max(rows: list[dict], velocity: str = "v_bar") -> dict[tuple[str, int, float], float]:
    """delta at the largest forward velocity for each (gait, n, omega) delta sweep."""
    return {k: max(points, key=lambda p: p[1])[0]
            for k, points in group(rows, ("gait", "n", "omega"), "delta", velocity).items() if len(points) > 2}


def typical_delta_max(table: dict[tuple[str, int, float], float], gait: str, n: int) -> float:
    """The most common delta_max over omega (the paper: 'for almost all values of omega'); ties: smaller."""
    values = [v for (g, m, _), v in table.items() if g == gait and m == n]
    if not values:
        return math.nan
    counts = Counter(values)
    best = max(counts.values())
    return min(v for v, c in counts.items() if c == best)


def paper_matches(table: dict, gaits=("lateral_undulation", "eel_like"), ns=(5, 10, 20)) -> int:
    """How many of the paper's delta_max values the table reproduces."""
    return sum(typical_delta_max(table, g, n) == PAPER_DELTA_MAX[(g, n)] for g in gaits for n in ns)


@dataclass
class Check:
    """One monotonicity or unimodality statement over a family of series."""

    statement: str
    holding: int
    total: int
    worst: str  # the series that violates it most, with its numbers

    @property
    def passed(self) -> bool:
        """Whether every series of the check holds."""
        return self.total > 0 and self.holding == self.total


def _monotone_violation(points: list[tuple[float, float]], increasing: bool, floor: float = 0.0) -> float:
    """Largest relative step against the stated direction (0 if monotone within REL_TOL and ``floor``)."""
    worst = 0.0
    for (_, a), (_, b) in zip(points, points[1:], strict=False):
        step = (b - a) if increasing else (a - b)
        scale = max(abs(a), abs(b), 1e-12)
        if step < -(REL_TOL * scale + floor):
            worst = max(worst, -step / scale)
    return worst


def monotone(rows: list[dict], by: tuple[str, ...], x: str, y: str, increasing: bool, statement: str) -> Check:
    """Whether y is monotone in x in every family of rows grouped by ``by``."""
    families = {k: v for k, v in group(rows, by, x, y).items() if len(v) > 1}
    bad = {k: _monotone_violation(v, increasing, ABS_TOL.get(y, 0.0)) for k, v in families.items()}
    holding = sum(1 for v in bad.values() if v == 0.0)
    worst = ""
    if families and max(bad.values()) > 0:
        k = max(bad, key=bad.__getitem__)
        worst = (f"{dict(zip(by, k, strict=True))}: {y} against {x} = "
                 + ", ".join(f"{a:g}: {b:.4g}" for a, b in families[k]) + f" (worst step {bad[k]:.1%})")
    return Check(statement, holding, len(families), worst)


def _peaks(points: list[tuple[float, float]], floor: float = 0.0) -> int:
    """Number of separate maxima (1 = unimodal), ignoring steps below REL_TOL and ``floor``."""
    trend: list[int] = []
    for (_, a), (_, b) in zip(points, points[1:], strict=False):
        scale = max(abs(a), abs(b), 1e-12)
        if abs(b - a) > REL_TOL * scale + floor:
            s = 1 if b > a else -1
            if not trend or trend[-1] != s:
                trend.append(s)
    if not trend:
        return 1  # flat within tolerance: one (broad) maximum
    interior = sum(1 for a, b in zip(trend, trend[1:], strict=False) if a > b)  # a rise, then a fall
    return interior + (trend[0] < 0) + (trend[-1] > 0)  # plus maxima at either end of the sweep


def unimodal(rows: list[dict], by: tuple[str, ...], x: str, y: str, statement: str) -> Check:
    """Whether y has a single maximum in x in every family of rows grouped by ``by``."""
    families = {k: v for k, v in group(rows, by, x, y).items() if len(v) > 2}
    peaks = {k: _peaks(v, ABS_TOL.get(y, 0.0)) for k, v in families.items()}
    holding = sum(1 for p in peaks.values() if p == 1)
    worst = ""
    bad = [k for k, p in peaks.items() if p != 1]
    if bad:
        k = max(bad, key=lambda q: peaks[q])
        worst = (f"{dict(zip(by, k, strict=True))}: {peaks[k]} maxima in {y} against {x} = "
                 + ", ".join(f"{a:g}: {b:.4g}" for a, b in families[k]))
    return Check(statement, holding, len(families), worst)


@dataclass
class PropertyResult:
    """One of the paper's Properties 1-6 and the checks behind it."""
    name: str
    text: str
    checks: list[Check]

    @property
    def computed(self) -> list[Check]:
        """The checks these data can decide (a study that ran none of a check's series cannot)."""
        return [c for c in self.checks if c.total > 0]

    @property
    def passed(self) -> bool:
        """Whether every computed check holds."""
        return bool(self.computed) and all(c.passed for c in self.computed)

    @property
    def verdict(self) -> str:
        """PASS, FAIL or not computed."""
        return "not computed" if not self.computed else "PASS" if self.passed else "FAIL"


def properties(rows: list[dict]) -> list[PropertyResult]:
    """The paper's Properties 1-6, each as the monotonicity/unimodality statements it makes."""
    base = [r for r in rows if r.get("variant", "baseline") == "baseline"]
    f23 = [r for r in base if r["study"] in ("fig2", "fig3")]
    f45 = [r for r in base if r["study"] in ("fig4", "fig5")]
    f67 = [r for r in base if r["study"] in ("fig6", "fig7")]
    g = ("gait", "n")
    return [
        PropertyResult("Property 1", "alpha constant: v_bar increases with omega; rises with delta up to delta_max, "
                       "then falls", [
                           monotone(f23, g + ("delta",), "omega", "v_bar", True, "v_bar increases with omega"),
                           unimodal(f23, g + ("omega",), "delta", "v_bar", "v_bar has one maximum in delta")]),
        PropertyResult("Property 2", "P_avg decreases with delta; increases with omega", [
            monotone(f23, g + ("omega",), "delta", "p_avg", False, "P_avg decreases with delta"),
            monotone(f23, g + ("delta",), "omega", "p_avg", True, "P_avg increases with omega")]),
        PropertyResult("Property 3", "omega constant: v_bar increases with alpha; one maximum in delta", [
            monotone(f45, g + ("delta",), "alpha", "v_bar", True, "v_bar increases with alpha"),
            unimodal(f45, g + ("alpha",), "delta", "v_bar", "v_bar has one maximum in delta")]),
        PropertyResult("Property 4", "P_avg decreases with delta; increases with alpha", [
            monotone(f45, g + ("alpha",), "delta", "p_avg", False, "P_avg decreases with delta"),
            monotone(f45, g + ("delta",), "alpha", "p_avg", True, "P_avg increases with alpha")]),
        PropertyResult("Property 5", "delta constant: v_bar increases with omega and with alpha", [
            monotone(f67, g + ("alpha",), "omega", "v_bar", True, "v_bar increases with omega"),
            monotone(f67, g + ("omega",), "alpha", "v_bar", True, "v_bar increases with alpha")]),
        PropertyResult("Property 6", "delta constant: P_avg increases with omega and with alpha", [
            monotone(f67, g + ("alpha",), "omega", "p_avg", True, "P_avg increases with omega"),
            monotone(f67, g + ("omega",), "alpha", "p_avg", True, "P_avg increases with alpha")]),
    ]
