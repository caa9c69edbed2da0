"""The gait (eq. 19), the PD law (eq. 20) and the GaitController that combines them."""

import math

import numpy as np
import pytest
from support.robots import make

from snake_control.controller import GaitController
from snake_control.gait import Gait, GaitError, eel_like, scaling
from snake_control.pd import ControllerError, JointPD
from snake_energy.experiments.swim import SwimOptions, swim


def test_gait_derivatives_match_finite_differences():
    gait = Gait.from_degrees(10, 30, 90, 25, gamma_deg=5, shape="eel_like")
    h = 1e-6
    for t in (0.0, 0.37, 4.2):
        phi, phid, phidd = gait.reference(t)
        np.testing.assert_allclose(phid, (gait.reference(t + h)[0] - gait.reference(t - h)[0]) / (2 * h), atol=1e-7)
        fd = (gait.reference(t + h)[1] - gait.reference(t - h)[1]) / (2 * h)
        np.testing.assert_allclose(phidd, fd, atol=1e-6)


def test_gait_equation_19_values():
    gait = Gait.from_degrees(5, 20, 60, 30, gamma_deg=2)
    t = 0.8
    phi = gait.reference(t)[0]
    r = math.radians
    want = [r(20) * math.sin(r(60) * t + i * r(30)) + r(2) for i in range(4)]
    np.testing.assert_allclose(phi, want)
    assert gait.period == pytest.approx(6.0)


def test_eel_like_amplitudes_largest_at_the_tail():
    n = 10
    g = scaling("eel_like", n)
    np.testing.assert_allclose(g, [(n - i) / (n + 1) for i in range(1, n)])
    assert np.all(np.diff(g) < 0)
    assert eel_like(1, n) == pytest.approx(9 / 11)
    np.testing.assert_array_equal(scaling("lateral_undulation", n), 1.0)
    np.testing.assert_allclose(scaling(lambda i, n: i / n, 4), [0.25, 0.5, 0.75])


def test_phase_continuous_reference_equals_time_reference():
    gait = Gait.from_degrees(6, 20, 70, 20)
    for a, b in zip(gait.reference(1.3), gait.reference_from_phase(gait.omega * 1.3), strict=True):
        np.testing.assert_allclose(a, b)


@pytest.mark.parametrize("kwargs,message", [
    (dict(omega=0.0), "omega must be > 0"),
    (dict(alpha=math.nan), "alpha must be a finite number"),
    (dict(delta=math.inf), "delta must be a finite number"),
    (dict(n=1), "n must be an integer >= 2"),
    (dict(shape="zigzag"), "unknown gait 'zigzag'"),
    (dict(shape=lambda i, n: math.nan), "non-finite"),
])
def test_gait_validation(kwargs, message):
    base = dict(n=5, alpha=0.3, omega=1.0, delta=0.3)
    with pytest.raises(GaitError, match=message):
        Gait(**{**base, **kwargs})


def test_pd_law_equation_20_and_feedforward_variants():
    phi, phid = np.array([0.1, -0.2]), np.array([0.5, 0.0])
    ref, refd, refdd = np.array([0.2, 0.1]), np.array([0.3, -0.1]), np.array([-1.0, 2.0])
    pd = JointPD.create(2, kp=[200, 100], kd=5)
    fb = np.array([200, 100]) * (ref - phi) + 5 * (refd - phid)
    np.testing.assert_allclose(pd.torque(phi, phid, ref, refd, refdd), refdd + fb)
    velocity_ff = JointPD.create(2, [200, 100], 5, "velocity")
    np.testing.assert_allclose(velocity_ff.torque(phi, phid, ref, refd, refdd), refd + fb)
    np.testing.assert_allclose(JointPD.create(2, [200, 100], 5, "none").torque(phi, phid, ref, refd, refdd), fb)


@pytest.mark.parametrize("kwargs,message", [
    (dict(kp=0.0), "kp must be > 0"),
    (dict(kd=[1.0, 2.0]), "kd must be a scalar or 3 values"),
    (dict(kp=math.nan), "kp must be finite"),
    (dict(feedforward="jerk"), "feedforward must be one of"),
])
def test_pd_validation(kwargs, message):
    with pytest.raises(ControllerError, match=message):
        JointPD.create(3, **kwargs)


def test_pd_tracking_error_decays_from_an_offset_start():
    # Sign check of phi = D theta against D^T u: start 10 deg off the reference and watch it converge.
    model, ctrl = make(5, omega=60, delta=30)
    from scipy.integrate import solve_ivp

    from snake_energy.experiments.swim import closed_loop_rhs, initial_state

    x0 = initial_state(model, ctrl)
    x0[:5] += model.mats.heading_from_joints @ np.append(np.full(4, math.radians(10)), 0.0)
    sol = solve_ivp(closed_loop_rhs(model, ctrl), (0, 0.5), np.append(x0, [0, 0]), method="Radau", rtol=1e-8,
                    atol=1e-8, dense_output=True)
    err = [np.max(np.abs(model.joint_angles(sol.sol(t)[:5]) - ctrl.gait.reference(t)[0])) for t in (0.0, 0.05, 0.5)]
    assert err[0] == pytest.approx(math.radians(10), rel=1e-6)
    assert err[1] < 0.5 * err[0] and err[2] < 0.02 * err[0]


def test_lateral_undulation_swims_forward_head_first():
    model, ctrl = make(10)
    r = swim(model, ctrl, SwimOptions(distance=1.5))
    assert r.metrics.reached and r.metrics.v_bar_whole_run > 0.1
    x = r.x_final
    X, _ = model.link_positions(x)
    assert x[10] > 1.4 and X[-1] > X[0]  # moved along +x with link n, the head, in front


def test_controller_rejects_mismatched_sizes():
    with pytest.raises(ValueError, match="joints"):
        GaitController(Gait(n=5, alpha=0.3, omega=1.0, delta=0.3), JointPD.create(3))
