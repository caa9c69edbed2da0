"""A robot file's joint effort limit: every torque the integrators use is saturated there (ROS-free)."""

import math

import numpy as np
import pytest
import yaml

from snake_sim.params import ParameterError, config_dir, load_preset, params_from_mapping
from snake_sim.robot_description import urdf
from snake_sim.servo import JointCommand
from snake_sim.simulator_config import SimulatorConfig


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
    ({"torque": 2.0}, "joint_limits must be a mapping with effort"),
])
def test_impossible_limits_are_refused(limits, message):
    data = yaml.safe_load((config_dir() / "robots" / "paper.yaml").read_text())
    with pytest.raises(ParameterError, match=message):
        params_from_mapping({**data, "joint_limits": limits})


def test_the_implicit_pd_stepper_refuses_a_limit_it_cannot_apply(tmp_path):
    with pytest.raises(ValueError, match="stable_pd .* cannot saturate"):
        SimulatorConfig(preset=robot_file(tmp_path, {"effort": 0.5}), integrator="stable_pd").session()


def test_the_continuous_engines_refuse_a_robot_whose_joints_saturate(tmp_path):
    from snake_control import Gait, GaitController, JointPD
    from snake_energy.fast_swim import fast_swim
    from snake_energy.swim import swim
    from snake_sim.model import SnakeModel

    model = SnakeModel(load_preset(robot_file(tmp_path, {"effort": 0.5})))
    controller = GaitController(Gait.from_degrees(model.n, 20.0, 70.0, 20.0, 0.0), JointPD.create(model.n - 1))
    for engine in (swim, fast_swim):
        with pytest.raises(ValueError, match="continuous engines do not model"):
            engine(model, controller)
