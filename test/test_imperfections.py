"""Encoders, noise, the bus and a silent controller, as the simulator models them (ROS-free)."""

import numpy as np
import pytest

from snake_sim.engine.imperfections import DelayLine, Imperfections, StateChannel
from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.physics.servo import JointCommand


def test_a_delay_line_delivers_after_its_latency_in_order_and_loses_what_it_must():
    line = DelayLine(latency=3, jitter=0, loss=0.0, rng=np.random.default_rng(1))
    for k in range(5):
        line.push(k, k)
    assert line.due(2) == [] and line.due(3) == [0] and line.due(10) == [1, 2, 3, 4]
    jittery = DelayLine(latency=2, jitter=4, loss=0.25, rng=np.random.default_rng(2))
    delays = {}
    for k in range(4000):
        jittery.push(k, k)
        for item in jittery.due(k):
            delays[item] = k - item
    assert set(delays.values()) == {2, 3, 4, 5, 6}
    assert jittery.lost + len(delays) + len(jittery.due(10**9)) == 4000
    assert 0.22 < jittery.lost / 4000 < 0.28


def test_encoders_count_whole_steps_and_the_same_seed_draws_the_same_noise():
    imp = Imperfections(encoder_resolution=1e-3, angle_noise=1e-4, rate_noise=0.01, seed=5)
    phi, phid = np.linspace(-0.3, 0.3, 9), np.linspace(1.0, -1.0, 9)
    a, b = (StateChannel(imp, imp.generators()[0]) for _ in range(2))
    readings = [a.measure(phi, phid) for _ in range(2000)]
    assert all(np.array_equal(r[0], s[0]) and np.array_equal(r[1], s[1])
               for r, s in zip(readings, (b.measure(phi, phid) for _ in range(2000)), strict=True))
    angles = np.array([r[0] for r in readings])
    assert np.allclose(angles / 1e-3, np.round(angles / 1e-3), atol=1e-9)
    assert np.std(np.array([r[1] for r in readings]) - phid) == pytest.approx(0.01, rel=0.05)
    exact = StateChannel(Imperfections(), np.random.default_rng(0))
    assert exact.send(0, 0, phi, phid, np.zeros(9))[0][1].tolist() == phi.tolist()


@pytest.mark.parametrize("field, value, message", [
    ("angle_noise", -1.0, "angle_noise must be >= 0"),
    ("state_latency", 2.5, "state_latency must be a whole number of periods"),
    ("command_loss", 1.0, "command_loss must be 0 to 0.99"),  # the one declaration SimulatorConfig shares
])
def test_impossible_imperfections_are_refused(field, value, message):
    with pytest.raises(ValueError, match=message):
        Imperfections(**{field: value})


def realtime(**params):
    clock = [0.0]
    session = SimulatorConfig(mode="realtime", **params).session(clock=lambda: clock[0])
    return session, clock


def run_to(session, clock, k: int) -> None:
    while session.k < k:
        clock[0] = (session.k + 1.5) * session.dt
        session.tick()


def test_a_late_bus_delivers_each_command_its_latency_later():
    session, clock = realtime(command_latency=5)
    joints = session.model.n - 1
    run_to(session, clock, 10)
    push = JointCommand.pure_torque(np.full(joints, 0.5))
    session.hold_torque(push.effort)
    run_to(session, clock, 14)
    assert np.all(session.effort == 0)  # still on the bus
    run_to(session, clock, 16)
    assert np.allclose(session.effort, 0.5)


@pytest.mark.parametrize("action", ["hold", "hold_position", "zero_torque"])
def test_when_commands_stop_the_joints_do_what_command_timeout_action_says(action):
    session, clock = realtime(command_timeout=0.05, command_timeout_action=action)
    joints = session.model.n - 1
    session.hold_torque(np.full(joints, 0.3))
    run_to(session, clock, 40)
    assert np.allclose(session.effort, 0.3) and not session.timed_out
    run_to(session, clock, 300)
    if action == "hold":
        assert np.allclose(session.effort, 0.3) and session.diagnose().level != "warn"
    else:
        assert session.timed_out and session.counters.timeouts == 1
        assert "no joint command for" in session.diagnose().message
        if action == "zero_torque":
            assert np.all(session.effort == 0)
        else:  # the servo holds the angles reached at the timeout
            assert not np.allclose(session.effort, 0.3)
    session.hold_torque(np.full(joints, 0.2))  # a new command ends it
    run_to(session, clock, 302)
    assert not session.timed_out and np.allclose(session.effort, 0.2)


def rehearsal_run(seed: int, duration: float = 1.0):
    from snake_control import Gait, GaitController, JointPD
    from snake_energy.experiments.swim import initial_state
    from snake_sim.engine.sampled import run_sampled

    config = SimulatorConfig(encoder_resolution=1e-3, angle_noise=2e-4, rate_noise=5e-3, state_latency=2,
                             state_jitter=1, state_loss=0.02, command_latency=1, command_jitter=1,
                             command_loss=0.02, imperfection_seed=seed)
    session = config.session()
    model = session.model
    controller = GaitController(Gait.from_degrees(model.n, 20.0, 70.0, 20.0, 0.0), JointPD.create(model.n - 1))
    imperfections = config.imperfections()
    states, commands = imperfections.generators()
    return run_sampled(model, controller, initial_state(model, controller), 1e-3, duration, session.integrator,
                       StateChannel(imperfections, states),
                       DelayLine(config.command_latency, config.command_jitter, config.command_loss, commands))


def test_lockstep_with_a_late_lossy_bus_repeats_exactly_from_the_same_seed():
    a, b, c = rehearsal_run(3), rehearsal_run(3), rehearsal_run(4)
    assert np.array_equal(a.x, b.x) and np.array_equal(a.measured_phi, b.measured_phi, equal_nan=True)
    assert not np.array_equal(a.x, c.x)
    delivered = ~np.isnan(a.measured_phi[:, 0])
    assert 0.9 < delivered.mean() < 1.0  # some states lost on the bus, none of the rest held back for ever
    assert np.all(np.isfinite(a.x)) and np.max(np.abs(a.phi - a.measured_phi)[delivered]) < 0.01


def test_ros2_control_targets_step_a_lockstep_session_behind_a_late_bus():
    """Joint targets answer whatever state was delivered last (newest_stamp) and act from each period's
    own state, with a bus as without one."""
    from snake_sim.ros.topic_commands import TopicCommands

    session = SimulatorConfig(hardware_interface="topic_based", state_latency=2, command_latency=1,
                              imperfection_seed=2).session()
    names = [f"joint_{i + 1}" for i in range(session.model.n - 1)]
    commands = TopicCommands(names)
    commands.update(names, [0.2] * len(names), [], [])
    kv = np.full(len(names), 5.0)
    while session.k < 1000:
        session.take_outbox()
        if session.bus.unanswered:
            session.offer(commands.setpoint(session.kp, session.kd, kv), session.newest_stamp)
        else:
            session.watchdog()
    assert session.counters.stale == 0
    assert session.joints()[0] == pytest.approx(np.full(len(names), 0.2), abs=0.02)
