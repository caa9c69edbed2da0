import math

import numpy as np
import pytest
from support.robots import make

from snake_energy.experiments.swim import SwimOptions, initial_state, swim
from snake_sim.engine.sampled import run_sampled
from snake_sim.physics.fixed_step import FixedStepIntegrator, SimulationDiverged, closed_loop_fastest_rate


@pytest.fixture(scope="module")
def reference():
    model, ctrl = make(10, omega=120)
    x0 = initial_state(model, ctrl)
    r = swim(model, ctrl, SwimOptions(distance=100.0, t_max=0.4, rtol=1e-10, atol=1e-10, dense_output=True))
    return model, ctrl, x0, r.sol


def _state_error(model, run, sol, k):
    ref = sol(run.t[k])[: model.layout.size]
    return np.max(np.abs(run.x[k] - ref)) / np.max(np.abs(ref))


@pytest.mark.parametrize("integrator", ["rosenbrock", "rk4", "stable_pd"])
@pytest.mark.parametrize("dt,tol", [(1e-3, 5e-4), (5e-3, 3e-3)])
def test_impedance_commands_reproduce_the_continuous_solution(reference, integrator, dt, tol):
    # Differences come from sampling the controller (feedforward held per period), O(dt).
    model, ctrl, x0, sol = reference
    run = run_sampled(model, ctrl, x0, dt, 0.4, FixedStepIntegrator(model, integrator=integrator))
    assert _state_error(model, run, sol, -1) < tol
    # The joint work per period adds up to the continuous energy.
    assert run.work.sum() == pytest.approx(sol(0.4)[model.layout.energy], rel=10 * tol)


def test_auto_substeps_solve_the_sampled_problem(reference):
    model, ctrl, x0, _ = reference
    fine = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model, integrator="rk4", max_substep=1e-5))
    rk4 = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model, integrator="rk4"))
    rosenbrock = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model))
    stable = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model, integrator="stable_pd"))
    scale = np.max(np.abs(fine.x[-1]))
    assert np.max(np.abs(rk4.x[-1] - fine.x[-1])) < 1e-9 * scale
    assert np.max(np.abs(rosenbrock.x[-1] - fine.x[-1])) < 1e-4 * scale  # second order at 1/3 ms
    assert np.max(np.abs(stable.x[-1] - fine.x[-1])) < 1e-3 * scale


def test_rosenbrock_converges_at_second_order_and_keeps_its_work_accurate_for_stiff_gains(reference):
    model, ctrl, x0, _ = reference
    fine = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model, integrator="rk4", max_substep=1e-5))
    errs = []
    for substeps in (2, 4, 8):
        run = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model, substeps=substeps))
        errs.append(np.max(np.abs(run.x[-1] - fine.x[-1])))
    assert errs[2] < errs[1] / 3 < errs[0] / 9  # about 4x per halving, at least 3x
    stiff = FixedStepIntegrator(model)
    assert stiff.substep_count(x0, 1e-3, ctrl.pd.kd) == stiff.substep_count(x0, 1e-3, ctrl.pd.kd * 2) == 3
    rate = closed_loop_fastest_rate(model, x0, ctrl.pd.kd * 100)  # |lambda| h = 20 per substep from here on
    assert stiff.substep_count(x0, 1e-3, ctrl.pd.kd * 100) == math.ceil(rate * 1e-3 / 20)
    with pytest.raises(ValueError, match="at most 1000"):
        stiff.substep_count(x0, 1e-3, ctrl.pd.kd * 1e6)


def test_stable_pd_converges_at_first_order(reference):
    model, ctrl, x0, sol = reference
    errs = []
    for h in (2e-4, 1e-4):
        integ = FixedStepIntegrator(model, integrator="stable_pd", max_substep=h)
        errs.append(_state_error(model, run_sampled(model, ctrl, x0, 1e-3, 0.2, integ), sol, -1))
    assert errs[1] < 0.7 * errs[0]


def test_auto_substeps_follow_the_closed_loop_stiffness(reference):
    model, ctrl, x0, _ = reference
    rate = closed_loop_fastest_rate(model, x0, ctrl.pd.kd)
    assert 15_000 < rate < 17_500  # model-notes: about 16,300 1/s for n = 10, l = 0.07 m
    integ = FixedStepIntegrator(model, integrator="rk4")
    steps = integ.substep_count(x0, 1e-3, ctrl.pd.kd)
    assert 1e-3 / steps * rate < 0.5 * 2.785 + 1e-9


def test_effort_mode_at_1ms_is_reported_unstable(reference):
    model, ctrl, x0, _ = reference
    integ = FixedStepIntegrator(model, integrator="rk4", mode="effort")
    with pytest.raises(SimulationDiverged, match=r"effort mode .* \|lambda\| dt = 1[0-9]\.\d"):
        run_sampled(model, ctrl, x0, 1e-3, 0.4, integ)


def test_effort_mode_with_a_short_period_is_accurate(reference):
    model, ctrl, x0, sol = reference
    integ = FixedStepIntegrator(model, integrator="rk4", mode="effort")
    run = run_sampled(model, ctrl, x0, 5e-5, 0.05, integ)
    assert _state_error(model, run, sol, -1) < 1e-3


def test_lockstep_run_is_deterministic(reference):
    model, ctrl, x0, _ = reference
    a = run_sampled(model, ctrl, x0, 1e-3, 0.02, FixedStepIntegrator(model))
    b = run_sampled(model, ctrl, x0, 1e-3, 0.02, FixedStepIntegrator(model))
    assert np.array_equal(a.x, b.x) and np.array_equal(a.effort, b.effort)


@pytest.mark.parametrize("kwargs,message", [
    (dict(integrator="euler"), "integrator must be one of"),
    (dict(mode="position"), "mode must be one of"),
    (dict(substeps=0), "substeps must be"),
    (dict(safety=2.0), "safety"),
])
def test_bad_integrator_settings(reference, kwargs, message):
    with pytest.raises(ValueError, match=message):
        FixedStepIntegrator(reference[0], **kwargs)


@pytest.mark.slow  # a 17 s continuous reference at 1e-10
def test_default_engine_at_1ms_is_within_1e4_of_the_continuous_model_over_the_4m_cycle():
    model, ctrl = make(10)
    ref = swim(model, ctrl, SwimOptions(rtol=1e-10, atol=1e-10, dense_output=True))
    period, dt = ctrl.gait.period, 1e-3
    cycle = int(ref.metrics.time_to_distance // period)  # the gait cycle in which 4 m is reached
    run = run_sampled(model, ctrl, initial_state(model, ctrl), dt, cycle * period + 2 * dt, FixedStepIntegrator(model))
    k0, k1 = round((cycle - 1) * period / dt), round(cycle * period / dt)
    span = (k1 - k0) * dt
    v = np.array([model.forward_velocity(x) for x in run.x[k0 : k1 + 1]])
    v_bar, p_avg = np.sum(0.5 * (v[1:] + v[:-1])) * dt / span, run.work[k0:k1].sum() / span
    lay = model.layout
    v_ref = (ref.sol(k1 * dt)[lay.distance] - ref.sol(k0 * dt)[lay.distance]) / span
    p_ref = (ref.sol(k1 * dt)[lay.energy] - ref.sol(k0 * dt)[lay.energy]) / span
    assert v_bar == pytest.approx(v_ref, rel=1e-4) and p_avg == pytest.approx(p_ref, rel=1e-4)
