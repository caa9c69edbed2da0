"""Study outputs: tidy CSV, one PNG per figure in the paper's layout, and the Markdown report."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from snake_energy.experiments.study.analysis import delta_max, group, paper_matches, properties, typical_delta_max
from snake_energy.experiments.study.grid import (
    FIGURES,
    NS,
    PAPER_DELTA_MAX,
    SIMULATED_VARIANTS,
    VARIANT_MAX_DELTA,
    VARIANT_OMEGAS,
)

GAIT_TITLES = {"lateral_undulation": "lateral undulation", "eel_like": "eel-like motion"}


def write_csv(rows: list[dict], path: Path) -> Path:
    """The rows as one CSV (columns in order of first appearance)."""
    keys: list[str] = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)
    return path


def figure(rows: list[dict], name: str, path: Path) -> Path | None:
    """Panels v_bar, P_avg, COT (rows) by n (columns); x = delta (figs 2-5) or omega (figs 6-7)."""
    import matplotlib  # costly: matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # costly: matplotlib

    data = [r for r in rows if r["study"] == name and r.get("variant", "baseline") == "baseline"]
    if not data:
        return None
    x, curve = ("omega", "alpha") if name in ("fig6", "fig7") else ("delta", "omega" if name in ("fig2", "fig3")
                                                                     else "alpha")
    units = {"delta": "delta [deg]", "omega": "omega [deg/s]", "alpha": "alpha"}
    fig, axes = plt.subplots(3, 3, figsize=(13, 10), sharex=True)
    for col, n in enumerate(NS):
        for row_i, (key, label) in enumerate((("v_bar", "forward velocity [m/s]"), ("p_avg", "P_avg [W]"),
                                              ("cot", "COT"))):
            ax = axes[row_i, col]
            series = group([r for r in data if r["n"] == n], (curve,), x, key)
            for (c,), points in sorted(series.items()):
                ax.plot([p[0] for p in points], [p[1] for p in points], "o-", ms=3,
                        label=f"{curve} = {c:g}{' deg/s' if curve == 'omega' else ' deg'}")
            if key == "cot" and ax.has_data() and all(r["cot"] > 0 for r in data if r["n"] == n and
                                                          math.isfinite(r.get("cot", math.nan))):
                ax.set_yscale("log")  # COT spans decades: near delta = 0 the robot barely moves
            if row_i == 0:
                ax.set_title(f"n = {n}")
            if col == 0:
                ax.set_ylabel(label)
            if row_i == 2:
                ax.set_xlabel(units[x])
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    gait = data[0]["gait"]
    fig.suptitle(f"{name}: {GAIT_TITLES.get(gait, gait)}")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _fmt(v: float) -> str:
    return "-" if not isinstance(v, int | float) or not math.isfinite(v) else f"{v:g}"


def delta_max_section(rows: list[dict]) -> list[str]:
    """The report's delta_max table beside the paper's."""
    base = [r for r in rows if r["study"] in ("fig2", "fig3") and r.get("variant", "baseline") == "baseline"]
    if not base:
        return []
    table = delta_max(base)
    omegas = sorted({k[2] for k in table})
    out = ["## delta_max (alpha = 20 deg; delta at the largest steady-state v_bar)", "",
           "| gait | n | " + " | ".join(f"omega {w:g}" for w in omegas) + " | typical | paper | match |",
           "| --- | --- | " + " | ".join("---" for _ in omegas) + " | --- | --- | --- |"]
    for gait in ("lateral_undulation", "eel_like"):
        for n in NS:
            typical = typical_delta_max(table, gait, n)
            paper = PAPER_DELTA_MAX[(gait, n)]
            cells = " | ".join(_fmt(table.get((gait, n, w), math.nan)) for w in omegas)
            match = "not computed" if not math.isfinite(typical) else "yes" if typical == paper else "no"
            out.append(f"| {GAIT_TITLES[gait]} | {n} | {cells} | {_fmt(typical)} | {paper:g} | {match} |")
    return out + [""]


def properties_section(rows: list[dict]) -> list[str]:
    """The report's section on Properties 1-6."""
    out = ["## The paper's Properties 1-6, checked on these data", "",
           f"A series counts as monotone when no step goes against the stated direction by more than "
           f"{0.1:g} % (solver noise).", ""]
    for p in properties(rows):
        out.append(f"- **{p.name}: {p.verdict}** ({p.text})")
        for c in p.checks:
            if not c.total:
                out.append(f"  - {c.statement}: not computed (this study ran none of its series)")
                continue
            line = f"  - {c.statement}: {c.holding}/{c.total} series"
            if c.worst:
                line += f"; most against it: {c.worst}"
            out.append(line)
    return out + [""]


def variants_section(rows: list[dict]) -> list[str]:
    """The report's section on the readings of the paper (the variant swims)."""
    base = [r for r in rows if r["study"] in ("fig2", "fig3") and r.get("variant", "baseline") == "baseline"
            and r["omega"] in VARIANT_OMEGAS and r["delta"] <= VARIANT_MAX_DELTA]
    if not base:
        return []
    readings = [("baseline: l = 0.07 m, feedforward phidd*, steady-state v_bar, gait initial rates",
                 delta_max(base)),
                ("forward velocity = 4 m / time to 4 m", delta_max(base, "v_distance"))]
    for name in SIMULATED_VARIANTS:
        sub = [r for r in rows if r.get("variant") == name]
        if sub:
            readings.append((name.replace("_", " "), delta_max(sub)))
    cols = [(g, n) for g in ("lateral_undulation", "eel_like") for n in NS]
    out = ["## Readings of the paper and the delta_max each gives", "",
           f"Delta sweeps (0 to {VARIANT_MAX_DELTA:g} deg) at alpha = 20 deg and omega in "
           f"{', '.join(f'{w:g}' for w in VARIANT_OMEGAS)} deg/s; typical delta_max over omega.", "",
           "| reading | " + " | ".join(f"{'lat' if g == 'lateral_undulation' else 'eel'} n={n}" for g, n in cols)
           + " | matches the paper |", "| --- | " + " | ".join("---" for _ in cols) + " | --- |",
           "| paper | " + " | ".join(f"{PAPER_DELTA_MAX[c]:g}" for c in cols) + " | 6/6 |"]
    best = []
    for label, table in readings:
        matches = paper_matches(table)
        best.append((matches, label))
        out.append(f"| {label} | " + " | ".join(_fmt(typical_delta_max(table, g, n)) for g, n in cols)
                   + f" | {matches}/6 |")
    full = [label for m, label in best if m == 6]
    most = max(m for m, _ in best)
    closest = "; ".join(f"'{label}'" for m, label in best if m == most)
    out += ["", ("Reading(s) that reproduce the paper's delta_max values: " + "; ".join(full)) if full else
            f"No reading reproduces all six of the paper's delta_max values; the closest ({most}/6): {closest}.",
            "The energy reading (0..4 m vs steady state) changes COT and P_avg, not delta_max, "
            "which the velocity alone decides; the CSV has both (energy, cot; p_avg, p_avg_whole_run).", ""]
    return out


def write_report(rows: list[dict], out: Path, title: str, meta: dict) -> Path:
    """report.md for the rows, with the run's engine, method, tolerance and wall time."""
    lines = [f"# {title}", "",
             f"{len(rows)} swims ({sum(1 for r in rows if r.get('reached'))} reached the distance), "
             f"engine {meta.get('engine')} ({meta.get('method', 'Radau')}), tolerance {meta.get('rtol')}, "
             f"wall time {meta.get('wall', 0):.1f} s "
             f"on {meta.get('workers')} workers.", ""]
    extrapolated = [r for r in rows if r.get("extrapolated")]
    if extrapolated:
        never = [r for r in extrapolated if r.get("never_arrives")]
        circling = [r for r in never if str(r["never_arrives"]).startswith("circles")]
        lines += [f"{len(extrapolated)} swims settled into their periodic steady state and were finished in "
                  f"closed form from it (docs/study.md; columns extrapolated, extrapolated_from_cycle, "
                  f"circle_radius); {len(never)} of them never reach the distance ({len(circling)} circle inside "
                  f"it, {len(never) - len(circling)} make no net progress; column never_arrives).", ""]
    failed = [r for r in rows if r.get("error")]
    if failed:
        shown = "; ".join(f"{r['study']} n={r['n']} delta={r['delta']:g} omega={r['omega']:g}: {r['error']}"
                          for r in failed[:5])
        lines += [f"{len(failed)} swims failed: {shown}", ""]
    crossing = [r for r in rows if isinstance(r.get("links_cross_at"), float) and math.isfinite(r["links_cross_at"])]
    beyond = [r for r in rows if r.get("beyond_joint_limit")]
    if crossing or beyond:
        shown = ", ".join(sorted({f"{r['study']} n={r['n']}" for r in crossing + beyond}))
        lines += [f"Physically doubtful swims (kept in the figures; the model has no contact): {len(crossing)} "
                  f"with crossing links, {len(beyond)} beyond the joint limit "
                  f"(columns links_cross_at, beyond_joint_limit, max_joint_angle_deg; in {shown}).", ""]
    lines += delta_max_section(rows) + properties_section(rows) + variants_section(rows)
    figs = [f for f in FIGURES if (out / f"{f}.png").exists()]
    if figs:
        lines += ["## Figures", ""] + [f"![{f}]({f}.png)" for f in figs] + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
