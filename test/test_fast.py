
"""The compiled (numba) twins held directly to their numpy references: accelerations, servo law, a
whole RK4 control period, the state layout."""

from dataclasses import replace

import numpy as np
import pytest
from support.oracles import NumpyFixedStep

from snake_sim.physics import fast
from snake_sim.physics.fixed_step import FixedStepIntegrator
from snake_sim.physics.model import SnakeModel
from snake_sim.physics.servo import CommandAnchor, JointCommand, impedance_torque
from snake_sim.robot.params import load_preset
from snake_sim.robot.state import StateLayout, offsets


def random_state(model: SnakeModel, rng: np.random.Generator) -> np.ndarray:
    lay = model.layout
    x = np.empty(lay.size)
    x[lay.theta] = rng.uniform(-1.5, 1.5, model.n)
    x[lay.position] = rng.uniform(-2, 2, 2)
    x[lay.theta_dot] = rng.uniform(-3, 3, model.n)
    x[lay.velocity] = rng.uniform(-0.5, 0.5, 2)
    return x


@pytest.mark.parametrize("n", [2, 5, 10, 20])
@pytest.mark.parametrize("current", [(0.0, 0.0), (0.12, -0.07)])
def test_compiled_accelerations_equal_the_numpy_model(n, current):
    model = SnakeModel(load_preset("paper", n=n, current=current))
    constants = fast.constants(model)
    rng = np.random.default_rng(n)
    for _ in range(20):
        x = random_state(model, rng)
        u = rng.uniform(-2, 2, n - 1)
        thdd, pdd = model.accelerations(x, u)
        z = fast.accelerations(x, u, *constants)
        scale = max(1.0, float(np.max(np.abs(z))))
        np.testing.assert_allclose(z[:n], thdd, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(z[n:], pdd, rtol=0, atol=1e-12 * scale)


def test_compiled_servo_law_is_the_numpy_one():
    rng = np.random.default_rng(3)
    args = [rng.normal(size=7) for _ in range(5)] + [0.37] + [rng.normal(size=7) for _ in range(4)]
    np.testing.assert_array_equal(fast.impedance_torque(*args), impedance_torque(*args))


# Each joint-module feature alone and all together (rk4 refuses stops and the lag: they are stiff).
LIMITS = {
    "unlimited": ({}, 0.0),
    "saturating": ({"effort_limit": 0.4}, 0.0),
    "speed_limited": ({"effort_limit": 3.0, "velocity_limit": 0.1}, 0.0),
    "governed": ({"velocity_limit": 0.1}, 0.0),  # no effort limit: the motor only stops at its no-load speed
    "stops": ({"angle_limit": 0.5, "stop_stiffness": 200.0}, 0.0),
    "lagging": ({}, 4e-3),
    "everything": ({"effort_limit": 0.4, "velocity_limit": 0.1, "angle_limit": 0.5, "stop_stiffness": 200.0}, 4e-3),
}


# rk4 refuses stops and the lag (test_servo), so it meets the motor's limits only.
CASES = [(integrator, limits) for integrator in ("rk4", "rosenbrock") for limits in LIMITS
         if integrator == "rosenbrock" or not (LIMITS[limits][1] or "angle_limit" in LIMITS[limits][0])]


@pytest.mark.parametrize("integrator, limits", CASES)
@pytest.mark.parametrize("mode", ["impedance", "effort"])
@pytest.mark.parametrize("anchored", [False, True])
def test_compiled_period_equals_the_numpy_reference(integrator, mode, anchored, limits):
    fields, lag = LIMITS[limits]
    free_robot = load_preset("paper", n=6, current=(0.05, 0.02))
    robot = replace(free_robot, **fields)
    model = SnakeModel(robot)
    rng = np.random.default_rng(11)
    x = random_state(model, rng)
    x[model.layout.theta] *= 0.3  # joint angles up to 0.7 rad: two joints in their stops
    x[model.layout.theta_dot] *= 0.1
    joints = model.n - 1
    cmd = JointCommand(effort=rng.normal(size=joints), position=rng.normal(size=joints) * 0.3,
                       velocity=rng.normal(size=joints), kp=np.full(joints, 200.0), kd=np.full(joints, 5.0))
    anchor = None
    if anchored:
        anchor = CommandAnchor(age=2e-3, phi=rng.normal(size=joints) * 0.3, phid=rng.normal(size=joints))
    applied = rng.normal(size=joints) * 0.2
    kwargs = dict(integrator=integrator, mode=mode, substeps=13 if mode == "impedance" else 2, actuator_lag=lag)
    dt = 1e-3 if mode == "impedance" else 5e-5
    compiled = FixedStepIntegrator(model, **kwargs).step(x, dt, cmd, anchor, applied)
    reference = NumpyFixedStep(model, **kwargs).step(x, dt, cmd, anchor, applied)
    np.testing.assert_allclose(compiled.x, reference.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(compiled.effort, reference.effort, rtol=1e-12, atol=1e-11)
    assert compiled.work == pytest.approx(reference.work, rel=1e-11, abs=1e-15)
    assert (compiled.limited, compiled.at_stop) == (reference.limited, reference.at_stop)
    if "effort_limit" in fields:
        assert np.all(np.abs(compiled.effort) <= robot.effort_limit)
    if fields or lag:  # the random command meets each feature: it acts within the period
        free = FixedStepIntegrator(SnakeModel(free_robot), **{**kwargs, "actuator_lag": 0.0})
        assert np.max(np.abs(free.step(x, dt, cmd, anchor, applied).x - compiled.x)) > 1e-9


def test_state_layout_slices_are_the_eq_18_blocks():
    lay = StateLayout(4)
    x = np.arange(lay.size, dtype=float)
    theta, p, thd, pd = lay.split(x)
    assert theta.tolist() == [0, 1, 2, 3] and p.tolist() == [4, 5]
    assert thd.tolist() == [6, 7, 8, 9] and pd.tolist() == [10, 11]
    assert x[lay.coordinates].tolist() == list(range(6)) and x[lay.rates].tolist() == list(range(6, 12))
    assert (lay.energy, lay.distance) == (12, 13) and offsets(4) == (4, 6, 10, 12)
    np.testing.assert_array_equal(lay.assemble(theta, p, thd, pd), x)
    trajectory = np.vstack([x, x + 100])
    assert lay.split(trajectory)[1].tolist() == [[4, 5], [104, 105]]
