import math
from pathlib import Path

import pytest

from snake_sim.robot.params import (
    Geometry,
    ParameterError,
    RobotParams,
    load_preset,
    params_from_geometry,
    preset_names,
)

BASE = dict(n=10, l=0.07, m=0.6597, c_t=0.2639, c_n=8.4, mu_n=0.3958, lambda1=2.2988e-7, lambda2=4.3103e-4,
            lambda3=2.2629e-5)


def test_presets_load_by_name():
    assert {"paper", "paper_literal", "paper_geometry"} <= set(preset_names())
    for n in (5, 10, 20):
        p = load_preset("paper", n=n)
        assert p.n == n and p.l == 0.07 and p.m == 0.6597
        assert p.J == pytest.approx(0.6597 * 0.07**2 / 3)
    assert load_preset("paper_literal").l == 0.14
    assert load_preset("paper", current=(0.1, -0.2)).current == (0.1, -0.2)


def test_geometry_reproduces_paper_coefficients():
    p = params_from_geometry(10, Geometry(l=0.07))
    paper = load_preset("paper")
    for key in ("m", "c_t", "c_n", "mu_n", "lambda1", "lambda2", "lambda3"):
        got, want = getattr(p, key), getattr(paper, key)
        digits = len(f"{want:e}".split("e")[0].replace(".", "").rstrip("0"))  # as many as the paper prints
        assert float(f"{got:.{digits - 1}e}") == want, key
    assert load_preset("paper_geometry").c_n == pytest.approx(8.4)


def test_geometry_at_paper_literal_length_does_not_reproduce_paper_mass():
    # The reason the default is l = 0.07 m (docs/model.md).
    assert params_from_geometry(10, Geometry(l=0.14)).m == pytest.approx(2 * 0.6597, rel=1e-3)


@pytest.mark.parametrize("key,value,message", [
    ("n", 1, "n must be >= 2"),
    ("n", 2.5, "n must be an integer"),
    ("l", 0.0, "l must be > 0"),
    ("m", -1.0, "m must be > 0"),
    ("c_t", -0.1, "c_t must be >= 0"),
    ("c_n", -0.1, "c_n must be >= 0"),
    ("mu_n", -1e-3, "mu_n must be >= 0"),
    ("lambda1", -1.0, "lambda1 must be >= 0"),
    ("lambda2", -1.0, "lambda2 must be >= 0"),
    ("lambda3", -1.0, "lambda3 must be >= 0"),
    ("c_n", math.nan, "c_n must be finite"),
    ("m", math.inf, "m must be finite"),
    ("l", "abc", "l must be a number"),
    ("J", 0.0, "J must be > 0"),
    ("current", (0.1,), "current must be a pair"),
    ("current", (0.1, math.nan), "current V_y must be finite"),
])
def test_each_validation_rule_has_its_own_error(key, value, message):
    with pytest.raises(ParameterError, match=message):
        RobotParams(**{**BASE, key: value})


def test_unknown_preset_lists_the_available_ones():
    with pytest.raises(ParameterError, match="available: .*paper"):
        load_preset("nope")


def test_geometry_validation():
    with pytest.raises(ParameterError, match="a must be > 0"):
        Geometry(l=0.07, a=0.0)
    with pytest.raises(ParameterError, match="C_D must be >= 0"):
        Geometry(l=0.07, C_D=-1)


def _robot_dir(tmp_path, monkeypatch, files: dict[str, str]):
    import shutil

    cfg = tmp_path / "config"
    shutil.copytree(Path(__file__).resolve().parent.parent / "config", cfg)
    for name, text in files.items():
        (cfg / "robots" / f"{name}.yaml").write_text(text)
    monkeypatch.setenv("UNDERWATER_SNAKE_CONFIG", str(cfg))


@pytest.mark.parametrize(("text", "message"), [
    ("coefficients: [1, 2\n", "is not valid YAML at line 2"),
    ("coefficients:\n  l: 0.07\n", "missing coefficients: m, c_t"),
    ("coefficients: 5\n", "'coefficients' must be a mapping"),
    ("current: 3\ngeometry:\n  l: 0.07\n", "current must be a pair"),
])
def test_a_bad_robot_file_is_one_clear_parameter_error(tmp_path, monkeypatch, text, message):
    _robot_dir(tmp_path, monkeypatch, {"bad": text})
    with pytest.raises(ParameterError, match=message) as info:
        load_preset("bad")
    assert "bad.yaml" in str(info.value)


def test_a_robot_files_own_n_and_current_are_used_unless_overridden(tmp_path, monkeypatch):
    from snake_energy.experiments.swim import SwimOptions, simulate_swim

    _robot_dir(tmp_path, monkeypatch, {"five": "n: 5\ncurrent: [0.1, 0.0]\ngeometry:\n  l: 0.07\n"})
    result = simulate_swim(preset="five", distance=0.01, options=SwimOptions(t_max=2.0))
    assert result.model.n == 5 and result.model.params.current == (0.1, 0.0)
    assert simulate_swim(preset="five", n=4, current=(0.0, 0.0), distance=0.01).model.n == 4
