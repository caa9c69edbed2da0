import json
import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow  # every test here starts processes

CLI = [sys.executable, "-m", "snake_energy.experiments.swim_cli"]


def _run(*args):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=120, env=os.environ.copy())


def test_snake_swim_json_is_one_object_with_the_documented_keys():
    r = _run("--n", "10", "--gait", "lateral_undulation", "--alpha", "20", "--omega", "70", "--delta", "20",
             "--distance", "4", "--json")
    assert r.returncode == 0, r.stderr
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]
    assert len(lines) == 1
    out = json.loads(lines[0])
    for key in ("v_bar", "p_avg", "energy", "cot", "time_to_distance", "reached", "heading_change", "parameters",
                "max_joint_angle_deg", "links_cross_at"):
        assert key in out
    assert out["reached"] is True and 0.15 < out["v_bar"] < 0.35 and out["links_cross_at"] is None
    assert out["cot"] == pytest.approx(out["energy"] / (10 * 0.6597 * 9.81 * 4.0), rel=1e-9)
    assert out["parameters"]["alpha_deg"] == 20 and out["parameters"]["robot"]["l"] == 0.07


def test_snake_swim_human_summary():
    r = _run("--n", "5", "--distance", "0.5")
    assert r.returncode == 0, r.stderr
    assert "forward velocity" in r.stdout and "cost of transportation" in r.stdout


@pytest.mark.parametrize("args,message", [
    (["--n", "1"], "--n must be 2..100"),
    (["--n", "1000"], "--n must be 2..100"),
    (["--alpha", "100"], "beyond the joint limit of 90 deg"),
    (["--alpha", "1e9", "--allow-beyond-joint-limit"], "no joint turns 180 deg or more"),
    (["--alpha", "80", "--gamma", "15"], "joint angles of 95 deg"),
    (["--omega", "0"], "--omega must be > 0"),
    (["--alpha", "nan"], "alpha must be a finite number"),
    (["--preset", "nope"], "unknown robot preset"),
    (["--gait", "crawl"], "invalid choice"),
    (["--distance", "-2"], "distance must be a positive number"),
])
def test_bad_arguments_exit_2_with_a_message(args, message):
    r = _run(*args)
    assert r.returncode == 2
    assert message in r.stderr and "Traceback" not in r.stderr


def test_outputs_under_a_file_and_binary_inputs_are_one_line_errors(tmp_path, capsys):
    from snake_energy.experiments.optimize_cli import main as optimize
    from snake_energy.experiments.study.cli import main as study

    blocker = tmp_path / "file"
    blocker.write_text("x")
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(bytes(range(256)) * 4)
    assert optimize(["--n", "5", "--evaluations", "10", "--out", str(blocker / "opt"), "--no-progress"]) == 2
    for argv in (["custom", "--grid", str(binary)], ["fig2", "--out", str(blocker / "study")]):
        with pytest.raises(SystemExit) as exit_:
            study(argv)
        assert exit_.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert "cannot write to" in lines[0] and "Not a directory" in lines[0]
    assert any("cannot read" in line and "binary.yaml" in line for line in lines)
    assert sum("cannot write to" in line for line in lines) == 2 and "Traceback" not in "\n".join(lines)
