import numpy as np
import pytest
from conftest import make

from snake_energy.swim import SwimOptions, initial_state, swim
from snake_sim.fixed_step import FixedStepIntegrator, SimulationDiverged, closed_loop_fastest_rate
from snake_sim.session import run_sampled


@pytest.fixture(scope="module")
def reference():
    model, ctrl = make(10, omega=120)
    x0 = initial_state(model, ctrl)
    r = swim(model, ctrl, SwimOptions(distance=100.0, t_max=0.4, rtol=1e-10, atol=1e-10, dense_output=True))
    return model, ctrl, x0, r.sol


def _state_error(model, run, sol, k):
    ref = sol(run.t[k])[: 2 * model.n + 4]
    return np.max(np.abs(run.x[k] - ref)) / np.max(np.abs(ref))


@pytest.mark.parametrize("integrator", ["rk4", "stable_pd"])
@pytest.mark.parametrize("dt,tol", [(1e-3, 5e-4), (5e-3, 3e-3)])
def test_impedance_commands_reproduce_the_continuous_solution(reference, integrator, dt, tol):
    # Differences come from sampling the controller (feedforward held per period), O(dt).
    model, ctrl, x0, sol = reference
    run = run_sampled(model, ctrl, x0, dt, 0.4, FixedStepIntegrator(model, integrator=integrator))
    assert _state_error(model, run, sol, -1) < tol
    # The joint work per period adds up to the continuous energy.
    assert run.work.sum() == pytest.approx(sol(0.4)[2 * model.n + 4], rel=10 * tol)


def test_rk4_auto_substeps_solve_the_sampled_problem_exactly(reference):
    model, ctrl, x0, _ = reference
    fine = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model, max_substep=1e-5))
    auto = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model))
    stable = run_sampled(model, ctrl, x0, 1e-3, 0.1, FixedStepIntegrator(model, integrator="stable_pd"))
    scale = np.max(np.abs(fine.x[-1]))
    assert np.max(np.abs(auto.x[-1] - fine.x[-1])) < 1e-9 * scale
    assert np.max(np.abs(stable.x[-1] - fine.x[-1])) < 1e-3 * scale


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
