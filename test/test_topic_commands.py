"""ros2_control's topic-based commands, read as the joint modules take them (ROS-free)."""

import math

import numpy as np
import pytest

from snake_sim.physics.servo import ServoSetpoint, impedance_torque
from snake_sim.robot.robot_description import TopicBasedHardware, urdf
from snake_sim.ros.topic_commands import CommandRefused, TopicCommands

NAMES = ["joint_1", "joint_2", "joint_3"]
KP, KD, KV = np.full(3, 200.0), np.full(3, 5.0), np.full(3, 3.0)


def torque(setpoint: ServoSetpoint, phi_k, phid_k, tau, phi, phid):
    c = setpoint.at(np.asarray(phi_k, float), np.asarray(phid_k, float))
    return impedance_torque(c.effort, c.position, c.velocity, c.kp, c.kd, tau, np.asarray(phi, float),
                            np.asarray(phid, float), np.asarray(phi_k, float), np.asarray(phid_k, float))


def test_position_velocity_and_effort_joints_follow_their_loops_inside_the_period():
    setpoint = ServoSetpoint(position=np.array([0.3, math.nan, math.nan]), velocity=np.array([0.1, 2.0, math.nan]),
                             effort=np.array([0.5, 0.25, 1.5]), kp=KP, kd=KD, kv=KV)
    phi_k, phid_k, tau = [0.1, -0.2, 0.05], [0.4, 1.0, -0.3], 3e-4
    phi, phid = [0.11, -0.19, 0.06], [0.35, 1.2, -0.1]  # somewhere inside the period
    u = torque(setpoint, phi_k, phid_k, tau, phi, phid)
    assert u[0] == pytest.approx(0.5 + 200 * (0.3 + 0.1 * tau - 0.11) + 5 * (0.1 - 0.35))
    assert u[1] == pytest.approx(0.25 + 3 * (2.0 - 1.2))
    assert u[2] == pytest.approx(1.5)


def test_commands_by_name_in_any_order_subsets_keep_the_rest_and_unknown_names_are_said_once():
    commands = TopicCommands(NAMES)
    assert np.all(commands.setpoint(KP, KD, KV).at(np.zeros(3), np.zeros(3)).effort == 0)  # limp until told
    assert commands.update(["joint_3", "joint_1", "joint_2"], [0.3, 0.1, 0.2], [], []) == []
    assert commands.position.tolist() == [0.1, 0.2, 0.3]
    assert commands.update(["joint_2", "tail_fin"], [-0.2, 9.0], [], []) == ["tail_fin"]
    assert commands.update(["joint_2", "tail_fin"], [-0.25, 9.0], [], []) == []  # said once
    assert commands.position.tolist() == [0.1, -0.25, 0.3]
    assert math.isnan(commands.velocity[0]) and commands.received == 3


@pytest.mark.parametrize("names,position,velocity,message", [
    (["joint_1", "joint_2"], [0.1], [], "position has 1 values for 2 names"),
    (["joint_1"], [math.nan], [], "position holds NaN or inf"),
    (["joint_1", "joint_1"], [0.1, 0.2], [], "a joint is named twice"),
    (["joint_1"], [], [math.inf], "velocity holds NaN or inf"),
])
def test_a_message_that_cannot_be_read_is_refused_whole(names, position, velocity, message):
    commands = TopicCommands(NAMES)
    with pytest.raises(CommandRefused, match=message):
        commands.update(names, position, velocity, [])
    assert commands.received == 0 and np.all(np.isnan(commands.position))


def test_the_urdf_declares_the_topic_based_hardware_with_its_topics_and_interfaces():
    from snake_sim.robot.params import load_preset

    text = urdf(load_preset("paper", n=4), hardware=TopicBasedHardware("/cmd", "/states", "velocity"))
    assert "<plugin>topic_based_ros2_control/TopicBasedSystem</plugin>" in text
    assert '<param name="joint_commands_topic">/cmd</param>' in text
    assert '<param name="joint_states_topic">/states</param>' in text
    assert text.count('<command_interface name="velocity"/>') == 3
    assert text.count('<state_interface name="effort"/>') == 3
    assert "ros2_control" not in urdf(load_preset("paper", n=4), hardware=None)


def test_a_velocity_gain_the_integrator_cannot_follow_is_refused_at_start():
    from snake_sim.engine.simulator_config import SimulatorConfig

    with pytest.raises(ValueError, match="velocity_gain 1e[+]09: rosenbrock would need"):
        SimulatorConfig(hardware_interface="topic_based", velocity_gain=1e9).session()
    with pytest.raises(ValueError, match="needs command_mode impedance"):
        SimulatorConfig(hardware_interface="topic_based", command_mode="effort").session()
    with pytest.raises(ValueError, match="joint_states_topic must be an absolute topic name"):
        SimulatorConfig(hardware_interface="topic_based", joint_states_topic="robot states").session()


def test_realtime_holds_the_targets_and_computes_each_period_from_its_own_state():
    from snake_sim.engine.simulator_config import SimulatorConfig

    clock = [0.0]
    session = SimulatorConfig(hardware_interface="topic_based", mode="realtime").session(clock=lambda: clock[0])
    commands = TopicCommands([f"joint_{i + 1}" for i in range(session.model.n - 1)])
    commands.update(commands.joint_names, [0.2] * len(commands.joint_names), [], [])
    session.hold_setpoint(commands.setpoint(session.kp, session.kd, session.kd))
    for k in range(1000):  # one second of periods under one held target
        clock[0] = (k + 1.5) * 1e-3
        session.tick()
    assert session.k == 1000 and session.counters.dropped_periods == 0
    assert session.joints()[0] == pytest.approx(np.full(session.model.n - 1, 0.2), abs=0.02)  # settled on it
