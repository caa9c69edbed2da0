"""Periodic steady-state extrapolation: the swim finished in closed form equals the swim integrated to
the end, on straight, circling and current cases, n = 5, 10, 20, both gaits."""

from __future__ import annotations

import math

import numpy as np
import pytest

from snake_control.controller import GaitController
from snake_control.gait import Gait
from snake_control.pd import JointPD
from snake_energy.experiments.fast_swim import fast_swim
from snake_energy.experiments.periodic import SteadyCycle
from snake_energy.experiments.swim import SwimOptions, swim
from snake_sim.physics.model import SnakeModel
from snake_sim.robot.params import load_preset

TIGHT = 1e-7


def robot(n, gait, alpha, omega, delta, gamma=0.0, current=(0.0, 0.0)):
    model = SnakeModel(load_preset("paper", n=n, current=current))
    return model, GaitController(Gait.from_degrees(n, alpha, omega, delta, gamma, shape=gait), JointPD.create(n - 1))


def both(model, controller, distance, t_max=600.0, tol=TIGHT, settle=None):
    options = SwimOptions(distance=distance, rtol=tol, atol=tol, t_max=t_max)
    full = fast_swim(model, controller, options)
    settle_tolerance = options.settle_tolerance if settle is None else settle
    extrapolated = fast_swim(model, controller, SwimOptions(**{**options.__dict__, "extrapolate": True,
                                                                "settle_tolerance": settle_tolerance}))
    return full, extrapolated


CASES = {  # (n, gait, alpha, omega, delta, gamma, current), distance
    "straight n=5 lateral": ((5, "lateral_undulation", 20, 30, 90, 0.0, (0.0, 0.0)), 1.0),
    "straight n=10 eel": ((10, "eel_like", 20, 30, 60, 0.0, (0.0, 0.0)), 2.5),
    "straight n=20 eel": ((20, "eel_like", 20, 30, 60, 0.0, (0.0, 0.0)), 2.0),
    "circling n=5 lateral, gamma 5": ((5, "lateral_undulation", 20, 90, 30, 5.0, (0.0, 0.0)), 2.8),
    # With a current the heading must repeat too; at 1e-7 it drifts by 2e-7 per cycle: settle tolerance 2.
    "current n=10 lateral": ((10, "lateral_undulation", 20, 30, 60, 0.0, (0.02, 0.0)), 4.0),
}
SETTLE = {"current n=10 lateral": 2.0}


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_extrapolated_swims_equal_full_integration(name):
    (n, gait, alpha, omega, delta, gamma, current), distance = CASES[name]
    model, controller = robot(n, gait, alpha, omega, delta, gamma, current)
    full, ext = both(model, controller, distance, settle=SETTLE.get(name))
    assert full.metrics.reached and ext.metrics.reached and ext.extrapolated
    settled_at = ext.extrapolated_from_cycle * controller.gait.period
    assert ext.metrics.end_time > settled_at + controller.gait.period  # whole cycles were extrapolated
    for key in ("time_to_distance", "energy", "cot", "v_bar", "p_avg", "v_bar_whole_run", "p_avg_whole_run"):
        assert getattr(ext.metrics, key) == pytest.approx(getattr(full.metrics, key), rel=1e-5), key
    assert ext.metrics.heading_change == pytest.approx(full.metrics.heading_change, abs=1e-5)
    assert np.allclose(ext.x_final[: 2 * n + 2], full.x_final[: 2 * n + 2], atol=1e-4)
    if "circling" in name:
        assert ext.circle_radius == pytest.approx(1.49, abs=0.02)
    elif "current" in name:
        assert ext.steady.translation_only and ext.steady.heading_change == 0.0
    else:
        assert ext.circle_radius > 20


@pytest.mark.slow
def test_a_swim_circling_inside_the_distance_says_so():
    model, controller = robot(5, "lateral_undulation", 20, 90, 30, 5.0)
    full, ext = both(model, controller, 4.0, t_max=200.0)
    assert not full.metrics.reached and not ext.metrics.reached
    assert "circles inside" in ext.never_arrives and "circle radius 1.488 m" in ext.never_arrives
    farthest = np.hypot(*(full.x[:, model.layout.position] - full.x[0, model.layout.position]).T).max()
    assert farthest <= ext.steady.reachable() and farthest > 2 * ext.circle_radius  # the bound holds
    assert ext.metrics.end_time < 100 and full.metrics.end_time == pytest.approx(200.0)  # stopped when known
    assert ext.metrics.p_avg == pytest.approx(full.metrics.p_avg, rel=1e-5)


def test_the_paper_tolerance_study_swim_agrees_with_full_integration():
    """At the study's 1e-4 the two differ by the integrator's own error, not more."""
    model, controller = robot(10, "lateral_undulation", 20, 70, 20)
    full, ext = both(model, controller, 4.0, tol=1e-4)
    assert ext.extrapolated and ext.metrics.reached
    for key in ("time_to_distance", "energy", "v_bar", "p_avg"):
        assert getattr(ext.metrics, key) == pytest.approx(getattr(full.metrics, key), rel=2e-4), key


def steady_line(displacement: complex, beta: float, cycles: int = 0) -> SteadyCycle:
    """A synthetic steady cycle: a body that moves by ``displacement`` per cycle and turns by beta."""
    n, period = 3, 2.0
    tau = np.linspace(0.0, period, 21)
    x = np.zeros((tau.size, 2 * n + 4))
    x[:, :n] = (beta * tau / period)[:, None]
    x[:, n] = displacement.real * tau / period
    x[:, n + 1] = displacement.imag * tau / period
    x[:, n + 2:2 * n + 2] = beta / period
    x[:, 2 * n + 2] = displacement.real / period
    x[:, 2 * n + 3] = displacement.imag / period
    E = 3.0 * tau / period
    return SteadyCycle(n=n, period=period, t0=cycles * period, cycle=cycles, tau=tau, x=x, E=E,
                       fE=np.full_like(tau, 3.0 / period), s=tau / period, fs=np.full_like(tau, 1 / period),
                       origin=np.zeros(2))


def test_steady_cycle_geometry_in_closed_form():
    line = steady_line(0.1 + 0j, 0.0)
    assert math.isinf(line.circle_radius) and line.moves
    assert line.first_time_at_distance(1.0) == pytest.approx(20.0)  # ten cycles of 0.1 m, 2 s each
    assert line.energy_at(20.0) == pytest.approx(30.0) and line.forward_at(7.0) == pytest.approx(3.5)
    slow = steady_line(2e-3 + 0j, 0.0)
    assert slow.first_time_at_distance(1000.0) == pytest.approx(1e6)  # 500000 cycles, solved, not stepped
    turning = steady_line(0.1 + 0j, 2 * math.pi / 50)  # a 50-gon of 0.1 m sides
    radius = 0.1 / (2 * math.sin(math.pi / 50))
    assert turning.circle_radius == pytest.approx(radius)
    assert turning.first_time_at_distance(2 * radius + 0.01) is None
    assert "circles inside" in turning.never_arrives(2 * radius + 0.01)
    assert turning.first_time_at_distance(radius) is not None
    p = turning.state_at(50 * 2.0)  # one whole revolution: back at the start, heading turned by 2 pi
    assert p[3:5] == pytest.approx([0.0, 0.0], abs=1e-9) and p[:3] == pytest.approx([2 * math.pi] * 3)
    still = steady_line(1e-9 + 0j, 0.0)
    assert not still.moves and "no net progress" in still.never_arrives(1.0)


def test_the_reference_refuses_to_extrapolate():
    model, controller = robot(5, "lateral_undulation", 20, 70, 20)
    with pytest.raises(ValueError, match="fast_swim"):
        swim(model, controller, SwimOptions(extrapolate=True))
    with pytest.raises(ValueError, match="settle_tolerance"):
        SwimOptions(settle_tolerance=0.0)
