import numpy as np
import pytest
from support.robots import make

from snake_sim.physics.model import SnakeModel, closed_form_accelerations, constant_matrices, newton_euler_link_balance
from snake_sim.robot.params import load_preset


@pytest.mark.parametrize("n", [2, 3, 5, 10, 20])
@pytest.mark.parametrize("current", [(0.0, 0.0), (0.25, -0.15)])
def test_closed_form_equals_newton_euler(n, current):
    rng = np.random.default_rng(n)
    model = SnakeModel(load_preset("paper", n=n, current=current))
    for _ in range(5):
        x = rng.normal(size=model.layout.size)
        x[model.layout.theta] *= 0.8
        x[model.layout.rates] *= 1.5
        u = rng.normal(size=n - 1)
        z_ne = np.concatenate(model.accelerations(x, u))
        z_cf = np.concatenate(closed_form_accelerations(model, x, u))
        assert np.max(np.abs(z_ne - z_cf)) <= 1e-10 * np.max(np.abs(z_ne))
        # And both satisfy every link's force and torque balance.
        assert np.max(np.abs(newton_euler_link_balance(model, x, u, *model.accelerations(x, u)))) < 1e-10


def test_constant_matrices_shapes_and_identities():
    c = constant_matrices(6)
    assert c.A.shape == c.D.shape == (5, 6)
    assert np.array_equal(c.D[0, :2], [1.0, -1.0]) and np.array_equal(c.A[0, :2], [1.0, 1.0])
    np.testing.assert_allclose(c.K @ c.e, 0.0, atol=1e-13)
    np.testing.assert_allclose(c.K @ c.K.T, c.V, atol=1e-13)


def test_kinematics_links_connect_and_cm_is_mean():
    rng = np.random.default_rng(3)
    model = SnakeModel(load_preset("paper", n=7))
    half = model.params.l
    x = rng.normal(size=model.layout.size)
    X, Y = model.link_positions(x)
    theta, p, _, _ = model.split(x)
    # Front end of link i equals back end of link i+1.
    np.testing.assert_allclose(X[:-1] + half * np.cos(theta[:-1]), X[1:] - half * np.cos(theta[1:]), atol=1e-13)
    np.testing.assert_allclose(Y[:-1] + half * np.sin(theta[:-1]), Y[1:] - half * np.sin(theta[1:]), atol=1e-13)
    assert X.mean() == pytest.approx(p[0]) and Y.mean() == pytest.approx(p[1])
    np.testing.assert_allclose(model.joint_angles(theta), theta[:-1] - theta[1:])


def test_link_velocities_match_finite_differences():
    rng = np.random.default_rng(4)
    model = SnakeModel(load_preset("paper", n=5))
    lay = model.layout
    x = rng.normal(size=lay.size)
    h = 1e-6
    qd = x[lay.rates]
    xp, xm = x.copy(), x.copy()
    xp[lay.coordinates] += h * qd
    xm[lay.coordinates] -= h * qd
    Xp, Yp = model.link_positions(xp)
    Xm, Ym = model.link_positions(xm)
    Xd, Yd = model.link_velocities(x)
    np.testing.assert_allclose(Xd, (Xp - Xm) / (2 * h), atol=1e-8)
    np.testing.assert_allclose(Yd, (Yp - Ym) / (2 * h), atol=1e-8)


def test_heading_and_forward_velocity():
    model = SnakeModel(load_preset("paper", n=4))
    x = np.zeros(12)
    x[:4] = [0.1, 0.2, 0.3, 0.4]
    x[10:] = [1.0, 2.0]
    assert model.heading(x) == pytest.approx(0.25)
    assert model.forward_velocity(x) == pytest.approx(np.cos(0.25) + 2 * np.sin(0.25))


def test_rest_stays_rest_without_torque_or_current():
    model = SnakeModel(load_preset("paper", n=10))
    rng = np.random.default_rng(0)
    x = np.zeros(24)
    x[:10] = rng.normal(size=10)  # any shape, at rest
    dx = model.state_derivative(x, np.zeros(9))
    np.testing.assert_array_equal(dx[:12], 0.0)
    np.testing.assert_allclose(dx[12:], 0.0, atol=1e-15)


def test_current_pushes_a_resting_robot_downstream():
    model = SnakeModel(load_preset("paper", n=5, current=(0.3, 0.0)))
    x = np.zeros(14)
    x[:5] = np.pi / 2  # broadside to the current
    pdd = model.accelerations(x, np.zeros(4))[1]
    assert pdd[0] > 0 and abs(pdd[1]) < 1e-12


def test_state_from_joints_round_trip():
    model, ctrl = make(6)
    phi, phid = ctrl.initial_joint_state()
    x = model.state_from_joints(phi, phid)
    np.testing.assert_allclose(model.joint_angles(x[:6]), phi, atol=1e-14)
    np.testing.assert_allclose(model.mats.D @ x[8:14], phid, atol=1e-14)
    assert abs(x[:6].mean()) < 1e-14 and abs(x[8:14].mean()) < 1e-14
