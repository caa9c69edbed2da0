"""A robot file's joint limits (motor torque and speed, mechanical stops) and the actuator lag: every
torque the integrators use goes through them, and the W-method follows the continuous ODE (ROS-free)."""

import math
from dataclasses import replace

import numpy as np
import pytest
import yaml
from scipy.integrate import solve_ivp

from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.physics.fixed_step import FixedStepIntegrator
from snake_sim.physics.model import SnakeModel
from snake_sim.physics.servo import JointCommand, ServoSetpoint, impedance_torque, motor_torque, stop_torque
from snake_sim.robot.params import ParameterError, config_dir, load_preset, params_from_mapping
from snake_sim.robot.robot_description import urdf


def robot_file(tmp_path, limits) -> str:
    data = yaml.safe_load((config_dir() / "robots" / "paper.yaml").read_text())
    data["joint_limits"] = limits
    path = tmp_path / "limited.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_the_effort_limit_saturates_every_torque_and_is_reported(tmp_path):
    preset = robot_file(tmp_path, {"effort": 0.5})
    assert load_preset(preset).effort_limit == 0.5 and math.isinf(load_preset("paper").effort_limit)
    session = SimulatorConfig(preset=preset).session()
    joints = session.model.n - 1
    hard = JointCommand(effort=np.full(joints, 3.0), position=np.full(joints, 0.8), velocity=np.zeros(joints),
                        kp=session.kp, kd=session.kd)
    efforts = []
    for _ in range(200):
        session.offer(hard, session.stamp_ns)
        efforts.append(session.effort.copy())
    assert np.max(np.abs(efforts)) == pytest.approx(0.5) and session.counters.saturated > 100
    values = session.diagnose().values
    assert values["effort_limit_Nm"] == "0.5" and float(values["saturation_time_s"]) > 0.1
    assert 'effort="0.5"' in urdf(session.model.params)


@pytest.mark.parametrize("limits, message", [
    ({"effort": -1.0}, "joint effort limit must be > 0"),
    ({"effort": "strong"}, "joint effort limit must be a number"),
    ({"torque": 2.0}, "joint_limits must be a mapping with any of effort, velocity, position"),
    ({"velocity": 0.0}, "joint velocity limit must be > 0"),
    ({"position": 3.5}, "joint angle limit must be < pi"),
    ({"position": 1.0, "stop_damping": -1.0}, "joint stop damping must be >= 0"),
])
def test_impossible_limits_are_refused(limits, message):
    data = yaml.safe_load((config_dir() / "robots" / "paper.yaml").read_text())
    with pytest.raises(ParameterError, match=message):
        params_from_mapping({**data, "joint_limits": limits})


def test_the_implicit_pd_stepper_refuses_a_limit_it_cannot_apply(tmp_path):
    with pytest.raises(ValueError, match="stable_pd .* cannot apply joint limits"):
        SimulatorConfig(preset=robot_file(tmp_path, {"effort": 0.5}), integrator="stable_pd").session()
    with pytest.raises(ValueError, match="rk4 is explicit"):
        SimulatorConfig(preset=robot_file(tmp_path, {"position": 0.3}), integrator="rk4").session()
    with pytest.raises(ValueError, match="rk4 is explicit"):
        SimulatorConfig(integrator="rk4", actuator_lag=0.002).session()
    with pytest.raises(ValueError, match="actuator_lag must be 0 to 1 s"):
        SimulatorConfig(actuator_lag=-0.002).session()


def held_command(phi: np.ndarray, phid: np.ndarray, target: float, rate: float = 0.4) -> JointCommand:
    """A position servo's command towards ``target`` (moving at ``rate``) from the state (phi, phid)."""
    joints = phi.size
    return ServoSetpoint(position=np.full(joints, target), velocity=np.full(joints, rate), effort=np.zeros(joints),
                         kp=np.full(joints, 200.0), kd=np.full(joints, 5.0), kv=np.ones(joints)).at(phi, phid)


@pytest.mark.parametrize("fields, lag", [
    ({"effort_limit": 0.3, "velocity_limit": 2.0}, 0.0),
    pytest.param({"angle_limit": 0.2}, 0.0, marks=pytest.mark.slow),  # a ringing stop: Radau takes seconds
    pytest.param({}, 0.003, marks=pytest.mark.slow),  # a ringing servo, likewise
    ({"effort_limit": 0.3, "velocity_limit": 2.0, "angle_limit": 0.2}, 0.003),
], ids=["motor", "stops", "lag", "all"])
def test_the_w_method_follows_the_continuous_ode_of_the_limited_lagging_joint(fields, lag):
    """One 20 ms period under a held command that drives every joint past its stop, against Radau at
    rtol 1e-10 on the ODE itself: state [x; a] with a' = (c - a) / T, the motor's envelope on the demand c,
    the stops' reaction on top (an independent integration of the same equations). Fine substeps: a stop
    and a lagging servo ring at kHz on these light links, which three substeps per period keep stable,
    not accurate."""
    model = SnakeModel(replace(load_preset("paper", n=4), **fields))
    integrator = FixedStepIntegrator(model, substeps=4000, actuator_lag=lag)
    joints, size, dt = model.n - 1, model.layout.size, 0.02
    x0 = model.state_from_joints(np.full(joints, 0.15), np.zeros(joints))
    phi_k, phid_k = model.joints(x0)
    cmd = held_command(phi_k, phid_k, 0.35)

    def rhs(t, y):
        phi, phid = model.joints(y[:size])
        c = motor_torque(impedance_torque(cmd.effort, cmd.position, cmd.velocity, cmd.kp, cmd.kd, t, phi, phid,
                                          phi_k, phid_k), phid, integrator.limits)
        a = y[size:size + joints] if lag else c
        dx = model.state_derivative(y[:size], a + stop_torque(phi, phid, integrator.limits))
        return np.concatenate([dx, (c - a) / lag if lag else np.zeros(joints), [a @ phid]])

    exact = solve_ivp(rhs, (0, dt), np.concatenate([x0, np.zeros(joints), [0.0]]), method="Radau", rtol=1e-10,
                      atol=1e-12, max_step=1e-4).y[:, -1]
    result = integrator.step(x0, dt, cmd, applied=np.zeros(joints))
    np.testing.assert_allclose(result.x, exact[:size], rtol=0, atol=2e-4 * np.max(np.abs(exact[:size])))
    assert result.work == pytest.approx(exact[-1], rel=1e-4)
    if lag:
        np.testing.assert_allclose(result.effort, exact[size:size + joints], rtol=0, atol=1e-3)
    if fields == {"angle_limit": 0.2}:
        assert result.at_stop and np.max(model.joints(result.x)[0]) > 0.2
    if "effort_limit" in fields:
        assert result.limited


def test_a_stiff_stop_holds_the_joint_at_three_substeps_per_period(tmp_path):
    """A servo that pushes its joints 0.5 rad past a 1e5 N m/rad stop for 2 s: the W-method stays stable at
    the default three substeps, the joints rest where the motor torque meets the stop, and the counters see it."""
    preset = robot_file(tmp_path, {"effort": 1.0, "position": 0.3, "stop_stiffness": 1e5, "stop_damping": 20.0})
    session = SimulatorConfig(preset=preset).session()
    for _ in range(2000):
        cmd = held_command(*session.joints(), 0.8, rate=0.0)
        assert session.offer(cmd, session.stamp_ns) and session.failed is None
    # The motors give their 1 N m against the stops: 1e-5 rad deep each at rest, a few times that while the
    # coiled body still turns.
    phi = session.joints()[0]
    assert np.all(phi > 0.3) and np.all(phi < 0.3 + 5e-5)
    assert session.counters.at_stop > 1500 and session.counters.saturated > 1500
    values = session.diagnose().values
    assert values["angle_limit_rad"] == "0.3" and float(values["stop_time_s"]) > 1.5


def test_the_continuous_engines_refuse_a_robot_whose_joints_saturate(tmp_path):
    from snake_control import Gait, GaitController, JointPD
    from snake_energy.experiments.fast_swim import fast_swim
    from snake_energy.experiments.swim import swim
    from snake_sim.physics.model import SnakeModel

    model = SnakeModel(load_preset(robot_file(tmp_path, {"effort": 0.5})))
    controller = GaitController(Gait.from_degrees(model.n, 20.0, 70.0, 20.0, 0.0), JointPD.create(model.n - 1))
    for engine in (swim, fast_swim):
        with pytest.raises(ValueError, match="continuous engines do not model"):
            engine(model, controller)
