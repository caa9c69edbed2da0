import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from support.robots import make

from snake_energy.experiments.swim import SwimOptions, closed_loop_jacobian, closed_loop_rhs, initial_state, swim
from snake_sim.physics.model import fluid_power


@pytest.mark.slow  # tens of seconds of integration
def test_work_energy_identity_over_15_s_with_all_fluid_forces():
    # d/dt (rigid-body kinetic energy) = joint power + fluid power (constraint forces do no work).
    model, ctrl = make(5, omega=90, delta=30, current=(0.05, -0.03))
    lay = model.layout
    base = closed_loop_rhs(model, ctrl)

    def rhs(t, y):
        dy = base(t, y[:-1])
        return np.append(dy, fluid_power(model, y[: lay.size], dy[lay.theta_dot], dy[lay.velocity]))

    x0 = initial_state(model, ctrl)
    sol = solve_ivp(rhs, (0.0, 15.0), np.concatenate([x0, [0.0, 0.0, 0.0]]), method="Radau", rtol=1e-10, atol=1e-10,
                    jac=closed_loop_jacobian(rhs, lay.size))
    assert sol.success
    y = sol.y[:, -1]
    dke = model.kinetic_energy(y[: lay.size]) - model.kinetic_energy(x0)
    joint_work, fluid_work = y[lay.energy], y[lay.distance + 1]  # fluid work follows E and s
    scale = abs(joint_work) + abs(fluid_work)
    assert joint_work > 0.5 and fluid_work < -0.5
    assert abs(dke - (joint_work + fluid_work)) <= 1e-6 * scale


@pytest.mark.slow  # tens of seconds of integration
def test_mirrored_gait_gives_mirrored_trajectory():
    model, ctrl = make(5, omega=90, delta=30)
    mirror = make(5, alpha=-20.0, omega=90, delta=30)[1]
    opts = SwimOptions(distance=100.0, t_max=10.0, rtol=1e-9, atol=1e-9, dense_output=True)
    a, b = swim(model, ctrl, opts), swim(model, mirror, opts)
    lay = model.layout
    for t in (2.0, 6.0, 10.0):
        ya, yb = a.sol(t), b.sol(t)
        np.testing.assert_allclose(yb[lay.theta], -ya[lay.theta], atol=1e-7)  # link angles
        (pxa, pya), (pxb, pyb) = ya[lay.position], yb[lay.position]
        assert pxb == pytest.approx(pxa, abs=1e-7) and pyb == pytest.approx(-pya, abs=1e-7)
        assert yb[lay.energy] == pytest.approx(ya[lay.energy], rel=1e-6)  # same energy
    assert abs(a.sol(10.0)[lay.position][1]) > 1e-4  # the mirror is not trivial


def test_paper_case_metrics_are_physical_and_reproducible():
    model, ctrl = make(10)
    m = swim(model, ctrl).metrics
    assert m.reached and m.distance == pytest.approx(4.0)
    assert 0.15 < m.v_bar < 0.35 and 0.2 < m.p_avg < 1.5
    assert m.time_to_distance == pytest.approx(4.0 / m.v_bar_whole_run, rel=0.1)
    assert m.cot == pytest.approx(m.energy / (10 * 0.6597 * 9.81 * 4.0))
    assert m.v_bar_whole_run < m.v_bar  # start-up is slower than steady state
    # Newton-Euler engine and the printed closed form give the same swim.
    m_cf = swim(model, ctrl, SwimOptions(dynamics="closed_form")).metrics
    assert m_cf.v_bar == pytest.approx(m.v_bar, rel=1e-6) and m_cf.energy == pytest.approx(m.energy, rel=1e-6)


def test_time_cap_reports_not_reached():
    model, ctrl = make(5)
    m = swim(model, ctrl, SwimOptions(distance=4.0, t_max=3.0)).metrics
    assert not m.reached and math.isnan(m.time_to_distance) and m.end_time == pytest.approx(3.0)
    assert 0 < m.distance < 4.0


def test_bad_options_are_refused():
    with pytest.raises(ValueError, match="distance"):
        SwimOptions(distance=-1)
    with pytest.raises(ValueError, match="dynamics"):
        SwimOptions(dynamics="euler")  # type: ignore[arg-type]


def test_simulate_swim_takes_a_robot_as_parameters_a_file_or_a_name(tmp_path):
    import shutil

    from snake_energy import simulate_swim
    from snake_sim.robot.params import config_dir, load_preset

    shutil.copy(config_dir() / "robots" / "paper.yaml", tmp_path / "mine.yaml")
    kwargs = dict(n=5, distance=0.05)
    by_name = simulate_swim(**kwargs).metrics.energy
    by_file = simulate_swim(robot=tmp_path / "mine.yaml", **kwargs).metrics.energy
    by_params = simulate_swim(robot=load_preset("paper"), **kwargs).metrics.energy
    assert by_name == by_file == by_params > 0
