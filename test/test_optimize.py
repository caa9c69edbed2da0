"""snake-optimize: the front is non-dominated, reproducible, beats a grid of the same size, and its
params file runs through the nodes."""

from __future__ import annotations

import concurrent.futures as cf
import itertools
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml

from snake_control.gait import GaitError, LinearEnvelope, eel_like, gait_from_parameters, scaling
from snake_energy.experiments import optimize as opt

SPACE = opt.SearchSpace()
ROBOT = opt.Robot(n=5)
BUDGET = 100


@pytest.fixture(scope="module")
def serial():
    with cf.ThreadPoolExecutor(max_workers=1) as executor:  # the unit tier starts no process
        yield executor


@pytest.fixture(scope="module")
def search(serial):
    return opt.optimize(SPACE, ROBOT, evaluations=BUDGET, seed=3, executor=serial, progress=False)


def test_the_front_is_feasible_and_non_dominated(search):
    assert len(search.evaluations) == BUDGET and len(search.front) >= 5
    F = np.array([e.objectives("power") for e in search.front])
    for i, j in itertools.permutations(range(len(F)), 2):
        assert not (np.all(F[j] <= F[i]) and np.any(F[j] < F[i])), (search.front[i].params, search.front[j].params)
    assert all(e.feasible and e.v_bar > 0 and e.max_joint_angle_deg <= 90 and not e.links_cross for e in search.front)
    feasible = [e for e in search.evaluations if e.feasible]
    for e in feasible:  # nothing evaluated dominates the front
        f = np.array(e.objectives("power"))
        assert not np.any(np.all(f <= F, axis=1) & np.any(f < F, axis=1))


def test_a_seed_makes_the_run_reproducible(search, serial):
    again = opt.optimize(SPACE, ROBOT, evaluations=BUDGET, seed=3, executor=serial, progress=False)
    assert [e.row() for e in again.front] == [e.row() for e in search.front]
    other = opt.optimize(SPACE, ROBOT, evaluations=BUDGET, seed=4, executor=serial, progress=False)
    assert [e.row() for e in other.front] != [e.row() for e in search.front]


def test_the_search_beats_a_grid_of_the_same_size(search, serial):
    axes = (np.linspace(5, 50, 4), np.linspace(30, 150, 5), np.linspace(0, 90, 5))
    grid = list(serial.map(opt._Evaluate(SPACE.names, SPACE.family, ROBOT), itertools.product(*axes)))
    assert len(grid) == BUDGET
    G = np.array([e.objectives("power") for e in grid if e.feasible])
    G = G[opt.non_dominated(G)]
    F = np.array([e.objectives("power") for e in search.front])
    reference = opt.reference_point(F, G)
    assert opt.hypervolume(F, reference) > opt.hypervolume(G, reference)


def test_target_speed_refines_a_feasible_cheaper_gait(serial):
    result = opt.optimize(SPACE, ROBOT, evaluations=40, seed=1, executor=serial, progress=False, target_speed=0.1)
    refined = result.refined
    assert refined is not None and refined.feasible and refined.v_bar >= 0.1
    on_front = [e for e in result.evaluations[:40] if e.feasible and e.v_bar >= 0.1]
    assert refined.p_avg <= min(e.p_avg for e in on_front)
    assert len(result.evaluations) <= 40 + 40


def test_constraints_and_failures_are_reported():
    ev = opt.evaluate({"alpha": 50.0, "omega": 150.0, "delta": 0.0}, "lateral_undulation",
                      opt.Robot(n=5, joint_limit_deg=30.0, max_torque=0.01))
    assert not ev.feasible and ev.constraints[1] > 0 and ev.constraints[3] > 0 and ev.max_torque > 0.01
    bad = opt.evaluate({"alpha": 20.0, "omega": 60.0, "delta": 20.0}, "lateral_undulation", opt.Robot(preset="nope"))
    assert not bad.feasible and "unknown robot preset" in bad.error
    with pytest.raises(ValueError, match="gait family"):
        opt.SearchSpace(family="crawl")
    with pytest.raises(ValueError, match="low <= high"):
        opt.SearchSpace(alpha=(50.0, 5.0))


def test_the_envelope_family_contains_the_papers_gaits():
    n = 10
    assert np.allclose(scaling(LinearEnvelope(1.0, 1.0), n), 1.0)
    assert np.allclose(scaling(LinearEnvelope((n - 1) / (n + 1), 1 / (n + 1)), n), scaling(eel_like, n))
    gait = gait_from_parameters(n, {"gait": "envelope", "envelope": [0.8, 0.2], "alpha": 0.3, "omega": 1.0})
    assert gait.amplitudes[0] == pytest.approx(0.24) and gait.amplitudes[-1] == pytest.approx(0.06)
    with pytest.raises(GaitError, match="envelope"):
        gait_from_parameters(n, {"gait": "envelope", "envelope": [1.0]})
    with pytest.raises(GaitError, match="unknown gait"):
        gait_from_parameters(n, {"gait": "slither"})


def test_the_params_file_keeps_the_swim_setup_and_sets_the_gait():
    best = opt.Evaluation(params={"alpha": 30.0, "omega": 90.0, "delta": 40.0, "tail": 0.9, "head": 0.3},
                          v_bar=0.1, p_avg=0.05, cot=0.01)
    from snake_sim.robot.params import config_dir

    text = opt.params_file_text(best, "envelope", opt.Robot(n=5), (config_dir() / "swim.yaml").read_text())
    data = yaml.safe_load(text)
    c = data["controller"]["ros__parameters"]
    assert c["gait"] == "envelope" and c["envelope"] == [0.9, 0.3]
    assert c["alpha"] == pytest.approx(math.radians(30)) and c["omega"] == pytest.approx(math.radians(90))
    assert data["/**"]["ros__parameters"]["n"] == 5 and data["simulator"]["ros__parameters"]["mode"] == "lockstep"


@pytest.mark.slow
def test_cli_writes_every_output_and_best_yaml_runs_through_the_nodes(tmp_path):
    from support.ros import env_for, fresh_domain

    out = tmp_path / "opt"
    r = subprocess.run([sys.executable, "-m", "snake_energy.experiments.optimize_cli", "--n", "5", "--gait", "envelope",
                        "--evaluations", "40", "--seed", "2", "--out", str(out), "--json", "--no-progress",
                        "--min-speed", "0.15"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout.splitlines()[-1])
    assert summary["evaluations"] == 40 and summary["hypervolume"] > 0 and summary["front"]
    assert {"alpha", "omega", "delta", "tail", "head", "v_bar", "p_avg", "cot"} <= set(summary["front"][0])
    for name in ("front.csv", "all.csv", "front.png", "report.md", "best.yaml"):
        assert (out / name).stat().st_size > 100, name
    best = yaml.safe_load((out / "best.yaml").read_text())["controller"]["ros__parameters"]
    chosen = summary["best"]
    assert chosen["chosen_as"] == "the least-power gait with v_bar >= 0.15 m/s" and chosen["v_bar"] >= 0.15
    assert chosen["p_avg"] == min(f["p_avg"] for f in summary["front"] if f["v_bar"] >= 0.15)
    domain = fresh_domain()  # the swim's own distance (4 m), through the nodes, as a user runs it
    swim = subprocess.run([sys.executable, "-m", "snake_energy.launch", "--params-file", str(out / "best.yaml"),
                           "--composed", "--no-bag", "--json", "--domain-id", str(domain)],
                          capture_output=True, text=True, timeout=300, env=env_for(domain))
    assert swim.returncode == 0, swim.stderr
    result = json.loads(swim.stdout.splitlines()[-1])
    assert result["reached"] and result["distance"] >= 4.0 and best["gait"] == "envelope"
    assert result["sim_time"] < 4.0 / 0.15 + 2 * result["gait_period"]  # at the speed the optimizer found


@pytest.mark.parametrize("argv, message", [
    (["--alpha", "50", "5"], "alpha bounds must be finite with low <= high"),
    (["--omega", "-10", "10"], "omega must be > 0"),
    (["--current", "nan", "0"], "--current must be two finite numbers"),
    (["--n", "1000"], "--n must be 2..100"),
    (["--preset", "/nonexistent/robot.yaml"], "robot file not found"),
])
def test_impossible_search_settings_are_one_line_errors(argv, message, capsys):
    from snake_energy.experiments.optimize_cli import main

    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_best_yaml_is_the_least_power_gait_fast_enough_else_the_fastest():
    from snake_energy.experiments.optimize import Evaluation, choose_best

    def gait(v: float, p: float) -> Evaluation:
        return Evaluation(params={"alpha": 20.0, "omega": 70.0, "delta": 20.0}, v_bar=v, p_avg=p, cot=p / v)

    slow_and_cheap, fast, faster = gait(0.004, 0.001), gait(0.1, 0.05), gait(0.2, 0.04)
    front = [slow_and_cheap, fast, faster]
    assert choose_best(front, None, None, 0.05) == (faster, "the least-power gait with v_bar >= 0.05 m/s")
    assert choose_best(front, None, None, 0.5)[0] is faster
    assert "none on the front reaches 0.5 m/s" in choose_best(front, None, None, 0.5)[1]
    assert choose_best(front, fast, 0.1, 0.05) == (fast, "the cheapest gait with v_bar >= 0.1 m/s (--target-speed)")
    assert choose_best([], None, None, 0.05) == (None, "no feasible gait")
