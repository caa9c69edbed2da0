"""The study: fast path vs reference, grid definitions, property checks on synthetic data, Dask."""

import math
from pathlib import Path

import numpy as np
import pytest

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.pd import JointPD
from snake_energy.experiments.fast_swim import fast_swim
from snake_energy.experiments.study.analysis import delta_max, monotone, properties, typical_delta_max, unimodal
from snake_energy.experiments.study.grid import (
    DELTAS,
    Case,
    GridError,
    custom_cases,
    figure_cases,
    study_cases,
    variant_cases,
)
from snake_energy.experiments.study.runner import run_case, run_cases
from snake_energy.experiments.swim import SwimOptions, swim
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset

KEYS = ("v_bar", "p_avg", "v_bar_whole_run", "p_avg_whole_run", "energy", "cot", "time_to_distance", "distance")


@pytest.mark.parametrize("method", ["Radau", "TR-BDF2"])
@pytest.mark.parametrize("n, gait, alpha, omega, delta, feedforward, rates, current", [
    # The slow tier: the reference takes seconds on these (a slow eel; n = 20).
    pytest.param(5, "eel_like", 30, 90, 40, "acceleration", "gait", (0.0, 0.0), marks=pytest.mark.slow),
    (10, "lateral_undulation", 20, 70, 20, "velocity", "zero", (0.0, 0.0)),
    (10, "lateral_undulation", 20, 70, 20, "acceleration", "gait", (0.05, -0.02)),
    pytest.param(20, "lateral_undulation", 40, 120, 10, "none", "gait", (0.0, 0.0), marks=pytest.mark.slow),
])
def test_fast_path_equals_the_reference(n, gait, alpha, omega, delta, feedforward, rates, current, method):
    model = SnakeModel(load_preset("paper", n=n, current=current))
    ctrl = GaitController(Gait.from_degrees(n, alpha, omega, delta, shape=gait),
                          JointPD.create(n - 1, feedforward=feedforward))
    opts = dict(distance=0.5, initial_rates=rates, t_max=100.0)
    fast = fast_swim(model, ctrl, SwimOptions(rtol=1e-10, atol=1e-10, method=method, **opts)).metrics.to_dict()
    ref = swim(model, ctrl, SwimOptions(rtol=1e-9, atol=1e-9, **opts)).metrics.to_dict()
    assert fast["reached"] and ref["reached"]
    for key in KEYS:
        if math.isfinite(ref[key]):
            assert fast[key] == pytest.approx(ref[key], rel=1e-6), key


def test_fast_path_at_the_paper_tolerance_is_close_and_rejects_bad_input():
    model = SnakeModel(load_preset("paper", n=10))
    ctrl = GaitController(Gait.from_degrees(10, 20, 70, 20), JointPD.create(9))
    ref = swim(model, ctrl, SwimOptions(rtol=1e-8, atol=1e-8)).metrics
    radau = fast_swim(model, ctrl, SwimOptions()).metrics  # rtol = atol = 1e-4, the paper's tolerances
    for key in ("v_bar", "p_avg", "energy", "time_to_distance"):
        assert getattr(radau, key) == pytest.approx(getattr(ref, key), rel=1e-4), key  # the fidelity target is 1e-3
    trbdf2 = fast_swim(model, ctrl, SwimOptions(method="TR-BDF2")).metrics  # ode23tb's method, second order
    assert trbdf2.v_bar == pytest.approx(ref.v_bar, rel=2e-3) and trbdf2.p_avg == pytest.approx(ref.p_avg, rel=3e-3)
    with pytest.raises(ValueError):
        fast_swim(model, GaitController(Gait.from_degrees(5, 20, 70, 20), JointPD.create(4)))
    with pytest.raises(ValueError):
        fast_swim(model, ctrl, SwimOptions(dynamics="closed_form"))
    with pytest.raises(ValueError, match="Radau or TR-BDF2"):
        fast_swim(model, ctrl, SwimOptions(method="LSODA"))


def test_the_closed_loop_does_not_depend_on_the_position():
    """The compiled Jacobian skips the CM position's columns: translation invariance, current included."""
    from snake_energy.experiments.fast_swim import FEEDFORWARD_CODES, closed_loop_rhs
    from snake_sim.physics import fast

    n = 6
    model = SnakeModel(load_preset("paper", n=n, current=(0.07, -0.03)))
    gait = Gait.from_degrees(n, 30, 90, 40)
    pd = JointPD.create(n - 1)
    args = (gait.amplitudes, np.arange(n - 1) * gait.delta, gait.omega, gait.gamma, np.asarray(pd.kp, float),
            np.asarray(pd.kd, float), FEEDFORWARD_CODES[pd.feedforward], *fast.constants(model))
    y = np.random.default_rng(3).normal(size=model.layout.size + 2)
    base, moved = np.empty_like(y), np.empty_like(y)
    closed_loop_rhs(0.37, y, base, *args)
    shifted = y.copy()
    shifted[model.layout.position] += (12.5, -7.25)
    closed_loop_rhs(0.37, shifted, moved, *args)
    assert np.array_equal(moved, base)


def test_grids_are_the_papers():
    assert DELTAS == tuple(range(0, 91, 5))
    f2 = figure_cases("fig2")
    assert len(f2) == 19 * 5 * 3 and {c.gait for c in f2} == {"lateral_undulation"}
    assert {c.omega for c in f2} == {30, 60, 90, 120, 150} and {c.alpha for c in f2} == {20}
    f5 = figure_cases("fig5")
    assert {c.gait for c in f5} == {"eel_like"} and {c.alpha for c in f5} == {10, 20, 30, 40, 50}
    assert {c.omega for c in f5} == {70}
    f6 = figure_cases("fig6")
    assert {(c.n, c.delta) for c in f6} == {(5, 35), (10, 15), (20, 15)}
    assert {c.omega for c in f6} == {30, 50, 70, 90, 110, 130, 150} and len(f6) == 3 * 5 * 7
    assert len(study_cases("all")) == 2 * (285 + 285 + 105)
    assert all(c.distance == 4.0 and c.n in (5, 10, 20) for c in study_cases("all"))
    variants = variant_cases(study_cases("all"))
    assert {c.variant for c in variants} == {"link_length_0.14", "feedforward_velocity", "feedforward_none",
                                             "initial_rates_zero"}
    assert {c.preset for c in variants if c.variant == "link_length_0.14"} == {"paper_literal"}
    with pytest.raises(GridError):
        figure_cases("fig9")


def test_custom_grid(tmp_path):
    grid = tmp_path / "grid.yaml"
    grid.write_text("n: [5, 10]\ndelta: [10, 20, 30]\ngait: eel_like\n")
    cases = custom_cases(grid)
    assert len(cases) == 6 and {c.gait for c in cases} == {"eel_like"} and {c.alpha for c in cases} == {20.0}
    grid.write_text("n: [5]\nspeed: 3\n")
    with pytest.raises(GridError, match="unknown keys"):
        custom_cases(grid)
    grid.write_text("omega: [-1]\n")
    with pytest.raises(GridError):
        custom_cases(grid)
    for bad, message in (("alpha: abc\n", "alpha must be a finite number"), ("alpha: .nan\n", "alpha must be"),
                         ("n: 4.5\n", "n must be an integer")):
        grid.write_text(bad)
        with pytest.raises(GridError, match=message):
            custom_cases(grid)


def _rows(study, gait, n, xs, key_x, fn, **fixed):
    return [dict(study=study, gait=gait, n=n, variant="baseline", **fixed, **{key_x: x}, **fn(x)) for x in xs]


def test_delta_max_and_unimodality_on_synthetic_data():
    rows = []
    for omega in (30, 60, 90):
        rows += _rows("fig2", "lateral_undulation", 10, DELTAS, "delta",
                      lambda d, w=omega: {"v_bar": w * 1e-3 * math.exp(-((d - 25) / 15) ** 2),
                                          "p_avg": w / (1 + d)}, omega=omega, alpha=20)
    table = delta_max(rows)
    assert set(table.values()) == {25}
    assert typical_delta_max(table, "lateral_undulation", 10) == 25
    assert unimodal(rows, ("omega",), "delta", "v_bar", "one max").passed
    assert monotone(rows, ("omega",), "delta", "p_avg", False, "decreasing").passed
    assert monotone(rows, ("delta",), "omega", "v_bar", True, "increasing in omega").passed
    two_peaks = _rows("fig2", "lateral_undulation", 10, DELTAS, "delta",
                      lambda d: {"v_bar": math.cos(math.radians(4 * d)) + 2, "p_avg": 1.0}, omega=70, alpha=20)
    check = unimodal(two_peaks, ("omega",), "delta", "v_bar", "one max")
    assert not check.passed and "maxima" in check.worst
    rising = _rows("fig2", "lateral_undulation", 10, DELTAS, "delta", lambda d: {"v_bar": 0.1, "p_avg": 1 + d},
                   omega=70, alpha=20)
    check = monotone(rising, ("omega",), "delta", "p_avg", False, "decreasing")
    assert not check.passed and check.holding == 0 and "p_avg" in check.worst


def test_properties_pass_and_fail_on_synthetic_data():
    def rows_for(sign):
        out = []
        for gait in ("lateral_undulation", "eel_like"):
            fig = {"lateral_undulation": ("fig2", "fig4", "fig6"), "eel_like": ("fig3", "fig5", "fig7")}[gait]
            for omega in (30, 90, 150):
                out += _rows(fig[0], gait, 10, DELTAS, "delta", lambda d, w=omega: {
                    "v_bar": w * math.exp(-((d - 20) / 20) ** 2), "p_avg": w * (2 - sign * d / 90)},
                    omega=omega, alpha=20)
            for alpha in (10, 30, 50):
                out += _rows(fig[1], gait, 10, DELTAS, "delta", lambda d, a=alpha: {
                    "v_bar": a * math.exp(-((d - 20) / 20) ** 2), "p_avg": a * (2 - d / 90)}, omega=70, alpha=alpha)
            for alpha in (10, 30, 50):
                out += _rows(fig[2], gait, 10, range(30, 151, 20), "omega", lambda w, a=alpha: {
                    "v_bar": a * w, "p_avg": a * w}, delta=15, alpha=alpha)
        return out

    assert all(p.passed for p in properties(rows_for(+1)))
    broken = {p.name: p.passed for p in properties(rows_for(-1))}  # P_avg now grows with delta
    assert not broken["Property 2"] and broken["Property 1"] and broken["Property 6"]
    # A study of one figure decides only what its rows can: the rest is "not computed", never FAIL.
    only_fig3 = [r for r in rows_for(+1) if r["study"] == "fig3"]
    verdicts = {p.name: p.verdict for p in properties(only_fig3)}
    assert verdicts["Property 1"] == verdicts["Property 2"] == "PASS"
    assert {verdicts[f"Property {k}"] for k in (3, 4, 5, 6)} == {"not computed"}
    from snake_energy.experiments.study.report import delta_max_section

    lateral = [line for line in delta_max_section(only_fig3) if line.startswith("| lateral undulation")]
    assert lateral and all(line.endswith("| not computed |") for line in lateral)


def test_runner_keeps_order_and_reports_failures():
    cases = [Case("custom", 5, "lateral_undulation", 20.0, 90.0, d, distance=0.05) for d in (20.0, 30.0)]
    rows = run_cases(cases, jobs=1, progress=False)
    assert [r["delta"] for r in rows] == [20.0, 30.0] and all(r["reached"] and not r["error"] for r in rows)
    row = run_case(Case("custom", 5, "lateral_undulation", 20.0, 90.0, 30.0, distance=10.0), t_max=2.0)
    assert not row["reached"] and math.isnan(row["time_to_distance"]) and row["end_time"] == pytest.approx(2.0)


def test_rows_flag_folded_bodies_and_joint_angles_beyond_the_limit(tmp_path):
    from snake_energy.experiments.study.report import write_report

    fine = run_case(Case("custom", 10, "lateral_undulation", 20.0, 70.0, 20.0, distance=0.05), t_max=2.0)
    assert math.isnan(fine["links_cross_at"]) and not fine["beyond_joint_limit"]
    assert fine["max_joint_angle_deg"] == pytest.approx(20.0, abs=0.5)
    folded = run_case(Case("custom", 20, "lateral_undulation", 50.0, 70.0, 20.0, distance=0.05), t_max=2.0)
    assert folded["links_cross_at"] == 0.0  # its start pose folds the body (docs/study.md)
    strict = run_case(Case("custom", 10, "lateral_undulation", 20.0, 70.0, 20.0, distance=0.05), t_max=2.0,
                      joint_limit_deg=15.0)
    assert strict["beyond_joint_limit"]
    report = write_report([fine, folded, strict], tmp_path, "t", {}).read_text()
    assert "1 with crossing links, 1 beyond the joint limit" in report


@pytest.mark.slow
def test_dask_local_cluster_runs_the_same_rows():
    from distributed import Client, LocalCluster

    cases = [Case("custom", 5, "eel_like", 20.0, 90.0, d, distance=0.05) for d in (30.0, 40.0, 50.0)]
    local = run_cases(cases, jobs=1, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        remote = run_cases(cases, executor=client.get_executor(), progress=False)
    for a, b in zip(local, remote, strict=True):
        assert a["v_bar"] == b["v_bar"] and a["energy"] == b["energy"]


def test_snake_study_cli_writes_csv_figures_and_report(tmp_path):
    from snake_energy.experiments.study.cli import main

    grid = tmp_path / "grid.yaml"
    grid.write_text("n: [5]\ndelta: [20, 40]\ndistance: 0.05\nomega: [90]\n")
    assert main(["custom", "--grid", str(grid), "--out", str(tmp_path / "out"), "--jobs", "1",
                 "--no-progress"]) == 0
    assert (tmp_path / "out" / "custom.csv").read_text().count("\n") == 3
    assert (tmp_path / "out" / "report.md").read_text().startswith("# Study custom")
    with pytest.raises(SystemExit):
        main(["custom", "--out", str(tmp_path / "x")])  # no --grid
    assert main(["custom", "--grid", str(grid), "--out", str(tmp_path / "trbdf2"), "--jobs", "1", "--no-progress",
                 "--method", "TR-BDF2"]) == 0
    assert "(TR-BDF2)" in (tmp_path / "trbdf2" / "report.md").read_text()
    for engine, method in (("reference", "TR-BDF2"), ("fast", "LSODA")):  # each engine's own methods only
        with pytest.raises(SystemExit):
            main(["custom", "--grid", str(grid), "--engine", engine, "--method", method])


def test_radau_constants_diagonalise_the_radau_iia_matrix():
    from snake_energy.experiments import fast_swim as fs

    s6 = math.sqrt(6.0)
    A = np.array([[(88 - 7 * s6) / 360, (296 - 169 * s6) / 1800, (-2 + 3 * s6) / 225],
                  [(296 + 169 * s6) / 1800, (88 + 7 * s6) / 360, (-2 - 3 * s6) / 225],
                  [(16 - s6) / 36, (16 + s6) / 36, 1 / 9]])  # Hairer & Wanner, Table IV.5.6
    assert np.allclose(A.sum(axis=1), fs.RADAU_C)
    assert np.allclose(fs.RADAU_T @ fs.RADAU_TI, np.eye(3), atol=1e-14)
    block = fs.RADAU_TI @ np.linalg.inv(A) @ fs.RADAU_T  # real eigenvalue, then the complex pair as a 2 x 2 block
    mu = fs.RADAU_MU_COMPLEX
    assert np.allclose(block, [[fs.RADAU_MU_REAL, 0, 0], [0, mu.real, -mu.imag], [0, mu.imag, mu.real]], atol=1e-12)


@pytest.mark.slow  # worker processes
def test_a_custom_study_takes_a_robot_file_anywhere(tmp_path, capsys):
    import csv

    import yaml

    from snake_energy.experiments.study.cli import main
    from snake_sim.robot.params import config_dir

    grid = tmp_path / "grid.yaml"
    grid.write_text("n: [5]\ndelta: [20]\nomega: [90]\n")
    robot = yaml.safe_load((config_dir() / "robots" / "paper.yaml").read_text())
    (tmp_path / "same.yaml").write_text(yaml.safe_dump(robot))
    robot["coefficients"]["c_n"] *= 2  # twice the normal drag: another robot
    (tmp_path / "draggy.yaml").write_text(yaml.safe_dump(robot))

    def study(preset: str) -> dict:
        out = tmp_path / f"out_{Path(preset).stem}"
        assert main(["custom", "--grid", str(grid), "--preset", preset, "--out", str(out), "--jobs", "1",
                     "--no-progress"]) == 0
        (row,) = csv.DictReader((out / "custom.csv").open())
        return row

    paper, same, draggy = study("paper"), study(str(tmp_path / "same.yaml")), study(str(tmp_path / "draggy.yaml"))
    assert same["v_bar"] == paper["v_bar"] and same["p_avg"] == paper["p_avg"]
    assert float(draggy["v_bar"]) != pytest.approx(float(paper["v_bar"]), rel=1e-3)
    with pytest.raises(SystemExit):
        main(["custom", "--grid", str(grid), "--preset", str(tmp_path / "none.yaml")])
    assert "robot file not found" in capsys.readouterr().err
