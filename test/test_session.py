"""The ROS-free stepping session: lockstep gating, real-time scheduling on a fake clock, late commands
anchored at the state they answer, stop at distance, pause and reset."""

import numpy as np
import pytest
from support.robots import make

from snake_energy.experiments.swim import initial_state
from snake_sim.engine.sampled import run_sampled
from snake_sim.engine.session import MAX_BEHIND, MAX_CATCH_UP, Event, SimulationSession
from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.physics.fixed_step import FixedStepIntegrator
from snake_sim.physics.servo import CommandAnchor, JointCommand

DT_NS = 1_000_000


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture(scope="module")
def robot():
    model, ctrl = make(5)
    return model, ctrl, initial_state(model, ctrl)


def session_for(robot, **kwargs):
    model, _, x0 = robot
    events: list[Event] = []
    clock = FakeClock()
    s = SimulationSession.create(model, FixedStepIntegrator(model), x0, DT_NS, listener=events.append, clock=clock,
                                 kp=np.full(model.n - 1, 200.0), kd=np.full(model.n - 1, 5.0), **kwargs)
    return s, events, clock


def answer(robot, session) -> JointCommand:
    return robot[1].command(session.t, *session.joints())


def test_lockstep_advances_only_on_the_answer_to_the_current_stamp(robot):
    s, events, _ = session_for(robot)
    cmd = answer(robot, s)
    assert not s.offer(cmd, DT_NS)  # an answer to a state not published yet
    assert s.k == 0 and s.counters.stale == 1
    assert s.offer(cmd, 0)
    assert s.k == 1 and events == [Event.STEPPED]
    assert not s.offer(cmd, 0)  # the same answer again (a resend's reply): stale, no step
    assert s.k == 1 and s.counters.stale == 2


def test_lockstep_holds_a_command_while_paused_and_applies_it_on_release(robot):
    s, events, _ = session_for(robot, start_paused=True)
    assert s.offer(answer(robot, s), 0)
    assert s.k == 0 and s.held is not None
    s.set_paused(False)
    assert events == [Event.RESEND, Event.STEPPED] and s.k == 1 and s.held is None


def test_run_sampled_is_the_session_stepped_by_a_controller(robot):
    model, ctrl, x0 = robot
    run = run_sampled(model, ctrl, x0, 1e-3, 0.01, FixedStepIntegrator(model))
    s, _, _ = session_for(robot)
    for _ in range(10):
        s.offer(answer(robot, s), s.stamp_ns)
    np.testing.assert_array_equal(run.x[-1], s.x)
    np.testing.assert_array_equal(run.effort[-1], s.effort)


def test_watchdog_counts_timeouts_and_resends_the_unanswered_state(robot):
    s, events, clock = session_for(robot, command_timeout=1.0)
    clock.now += 0.1
    assert s.watchdog() is None and events == []
    clock.now += 0.15
    assert s.watchdog() is None and events == [Event.UNANSWERED]
    clock.now += 0.1
    assert s.watchdog() is None and events == [Event.UNANSWERED]  # resends come every RESEND_AFTER
    clock.now += 1.5
    assert s.watchdog() == pytest.approx(1.85) and s.counters.timeouts == 1 and events[-1] is Event.UNANSWERED


def test_a_stalled_lockstep_run_warns_then_reports_an_error_until_commands_return(robot):
    s, _, clock = session_for(robot, command_timeout=1.0, stall_error_after=5.0)
    assert s.diagnose().level == "ok"
    for _ in range(30):  # the resends every 0.2 s must not hide the stall
        clock.now += 0.1
        s.watchdog()
    d = s.diagnose()
    assert d.level == "warn" and "waiting for a joint command for 3.0 s" in d.message
    clock.now += 2.5
    s.watchdog()
    d = s.diagnose()
    assert d.level == "error" and d.message.startswith("stalled: no joint command for 5.5 s")
    assert s.offer(answer(robot, s), s.stamp_ns) and s.diagnose().level == "ok"  # cleared by the next command
    s.set_paused(True)
    clock.now += 20.0
    assert s.diagnose().level == "ok"  # paused: nobody is expected to answer
    with pytest.raises(ValueError, match="command_timeout <= stall_error_after"):
        session_for(robot, command_timeout=2.0, stall_error_after=1.0)


def test_realtime_tick_advances_what_is_due_and_counts_late_ticks(robot):
    s, _, clock = session_for(robot, mode="realtime")
    assert s.tick() == 0
    clock.now += 0.0005
    assert s.tick() == 0
    clock.now += 0.0006  # 1.1 periods elapsed
    assert s.tick() == 1 and s.counters.late_ticks == 0
    clock.now += 0.003  # 4.1 periods: three due at once
    assert s.tick() == 3 and s.k == 4 and s.counters.late_ticks == 1
    assert s.counters.max_lateness == pytest.approx(0.0021, abs=1e-9)  # period 2 was due at 2 ms
    d = s.diagnose().values
    assert float(d["lateness_p99_s"]) == pytest.approx(0.0021, abs=1e-4) and float(d["lateness_p50_s"]) < 0.0021


def test_realtime_catches_up_a_stall_over_several_ticks_without_dropping(robot):
    s, _, clock = session_for(robot, mode="realtime")
    clock.now += 0.0255  # a 25 ms stall: 25 periods due
    assert [s.tick(), s.tick(), s.tick(), s.tick()] == [MAX_CATCH_UP, MAX_CATCH_UP, 5, 0]
    assert s.k == 25 and s.counters.dropped_periods == 0 and s.counters.late_ticks == 3


def test_realtime_drops_what_is_more_than_max_behind_and_lets_sim_time_slip(robot):
    s, _, clock = session_for(robot, mode="realtime")
    owed = int(MAX_BEHIND / s.dt)
    clock.now += MAX_BEHIND + 0.0305  # 30 periods more than it may owe
    assert s.tick() == MAX_CATCH_UP
    assert s.counters.dropped_periods == 30
    while s.tick():
        pass
    assert s.k == owed  # the dropped periods are not owed any more
    d = s.diagnose()
    assert d.level == "warn" and d.values["dropped_periods"] == "30"


def test_a_late_realtime_command_is_anchored_at_the_state_it_answers(robot):
    model, ctrl, x0 = robot
    s, _, clock = session_for(robot, mode="realtime")
    cmd0 = answer(robot, s)  # computed from the state at t = 0
    phi0, phid0 = s.joints()
    clock.now += 0.0021
    s.tick()  # two periods under the zero command before cmd0 arrives
    assert s.k == 2
    assert s.offer(cmd0, 0)
    x_before = s.x.copy()
    clock.now += 0.001
    assert s.tick() == 1
    expected = FixedStepIntegrator(model).step(x_before, 1e-3, cmd0, CommandAnchor(age=2e-3, phi=phi0, phid=phid0))
    np.testing.assert_array_equal(s.x, expected.x)
    assert not s.offer(cmd0, 123)  # answers no remembered state
    assert s.counters.stale == 1
    newer = answer(robot, s)
    assert s.offer(newer, s.stamp_ns) and s.held_answers == s.stamp_ns
    assert s.offer(cmd0, 0) and s.held_answers != 0  # an older answer never replaces a newer one


def test_realtime_history_is_bounded(robot):
    model, _, x0 = robot
    s = SimulationSession.create(model, FixedStepIntegrator(model), x0, DT_NS, mode="realtime", history_periods=5,
                                 clock=FakeClock())
    for _ in range(20):
        s.step(s.zero_command)
    assert list(s.plant.history) == [k * DT_NS for k in range(16, 21)]


def test_stop_at_distance_pauses_and_reports_reached(robot):
    model, ctrl, x0 = robot
    s, events, _ = session_for(robot, stop_distance=1e-4)
    while not s.paused:
        s.offer(answer(robot, s), s.stamp_ns)
    assert events[-1] is Event.REACHED and s.reached and s.distance() >= 1e-4
    assert s.diagnose().message == "reached stop_distance"
    k = s.k
    s.offer(answer(robot, s), s.stamp_ns)
    assert s.k == k  # held, not stepped
    # Un-pausing past the stop distance would change a result already reported: it stays stopped ...
    assert s.set_paused(False) is False and s.paused and s.k == k
    s.offer(answer(robot, s), s.stamp_ns)
    assert s.k == k
    # ... until the stop distance is raised.
    s.change_rules(stop_distance=1.0)
    assert s.set_paused(False) is True and not s.paused


def test_reset_returns_to_the_initial_state_and_keeps_time(robot):
    s, events, _ = session_for(robot, mode="realtime")
    for _ in range(3):
        s.step(answer(robot, s))
    s.offer(answer(robot, s), s.stamp_ns)
    s.reset()
    np.testing.assert_array_equal(s.x, s.plant.x0)
    assert s.k == 3 and s.held is None and list(s.plant.history) == [3 * DT_NS] and events[-1] is Event.RESEND


def test_divergence_stops_the_session_with_a_reason(robot):
    model, _, x0 = robot
    events = []
    s = SimulationSession(model, FixedStepIntegrator(model, mode="effort"), x0, DT_NS, listener=events.append)
    wild = JointCommand.pure_torque(np.full(model.n - 1, 50.0))
    for _ in range(200):
        if s.step(wild) is Event.FAILED:
            break
    assert s.failed and "diverged" in s.failed and events[-1] is Event.FAILED
    assert s.diagnose().level == "error" and s.offer(wild, s.stamp_ns) and s.k == len(events) - 1


def test_gains_are_validated(robot):
    s, _, _ = session_for(robot)
    with pytest.raises(ValueError, match="> 0"):
        s.set_gains(np.zeros(4), np.ones(4))
    with pytest.raises(ValueError, match="4 kp"):
        s.set_gains(np.ones(3), np.ones(3))
    s.set_gains(np.full(4, 2.0), np.full(4, 3.0))
    assert s.kp.tolist() == [2.0] * 4


@pytest.mark.parametrize(("change", "message"), [
    (dict(mode="warp"), "mode must be one of"), (dict(control_period=-1e-3), "control_period"),
    (dict(n=1), "n must be 2 to 100"), (dict(initial_pose=[0.0, 1.0]), "initial_pose"),
    (dict(initial_joint_positions=[0.1]), "initial_joint_positions must be 9"),
    (dict(default_kd=0.0), "default_kd must be > 0"), (dict(current=[float("nan"), 0.0]), "finite"),
])
def test_simulator_config_refuses_impossible_values(change, message):
    with pytest.raises(ValueError, match=message):
        SimulatorConfig(**change).session()


def test_simulator_config_builds_the_default_session():
    s = SimulatorConfig(initial_pose=(1.0, 2.0, 0.5)).session()
    assert s.mode == "lockstep" and s.dt_ns == 1_000_000 and s.model.n == 10
    assert s.model.heading(s.x) == pytest.approx(0.5) and s.x[s.model.layout.position].tolist() == [1.0, 2.0]


def test_gains_an_integrator_cannot_follow_are_refused_and_extreme_torques_fail_cleanly(robot):
    model, _, x0 = robot
    rk4 = SimulationSession(model, FixedStepIntegrator(model, integrator="rk4"), x0, DT_NS)
    with pytest.raises(ValueError, match="substeps per 1 ms"):
        rk4.set_gains(np.full(4, 200.0), np.full(4, 1e9))  # would be 2.5e9 RK4 substeps: a stalled simulator
    assert rk4.kd.tolist() == [1.0] * 4  # the last valid gains stay
    with pytest.raises(ValueError, match="substeps"):
        SimulationSession(model, FixedStepIntegrator(model, integrator="rk4"), x0, DT_NS, kd=np.full(4, 1e9))
    # rosenbrock is L-stable whatever kd, but its joint work goes wrong once the servo's |lambda| h is
    # large: stiffer gains get more substeps, and gains beyond MAX_SUBSTEPS are refused, not run.
    with pytest.raises(ValueError, match="substeps"):
        SimulationSession(model, FixedStepIntegrator(model), x0, DT_NS, kd=np.full(4, 1e9))
    stiff = SimulationSession(model, FixedStepIntegrator(model), x0, DT_NS, kd=np.full(4, 500.0))
    assert stiff.integrator.substep_count(x0, 1e-3, stiff.kd) > 3
    assert stiff.step(stiff.zero_command) is Event.STEPPED
    with pytest.raises(ValueError, match="lambda"):
        FixedStepIntegrator(model, substeps=3).substep_count(x0, 1e-3, np.full(4, 500.0))
    for integrator in ("rk4", "rosenbrock"):
        s = SimulationSession(model, FixedStepIntegrator(model, integrator=integrator), x0, DT_NS)
        assert s.step(JointCommand.pure_torque(np.full(4, 1e6))) is Event.FAILED
        assert "diverged" in s.failed


def test_only_runtime_parameters_change_while_the_simulator_runs():
    config = SimulatorConfig()
    assert config.changed({"stop_distance": 2.0, "use_sim_time": True}).stop_distance == 2.0
    assert config.clock_decimation == 10 and config.changed({"clock_decimation": 1}).clock_decimation == 1
    for change, message in (({"control_period": -0.001}, "control_period cannot change"),
                            ({"n": 3}, "n cannot change"), ({"mode": "warp"}, "mode cannot change"),
                            ({"stop_distance": -1.0}, "stop_distance must be"),
                            ({"command_timeout": 20.0}, "command_timeout <= stall_error_after"),
                            ({"publish_decimation": 0}, "publish_decimation"),
                            ({"clock_decimation": 0}, "clock_decimation must be >= 1"),
                            ({"marker_decimation": 0}, "marker_decimation must be >= 1")):
        with pytest.raises(ValueError, match=message):
            config.changed(change)


def test_realtime_deadlines_drive_the_spin_loop_on_schedule(robot):
    # ros_interface.spin runs the ticks at their deadlines (no 1 kHz rclpy timer) and waits no longer
    # than until the next one.
    from snake_sim.ros.interface import Ticks, spin

    s, _, clock = session_for(robot, mode="realtime")
    lockstep, _, _ = session_for(robot)
    assert lockstep.seconds_until_due() is None
    assert s.seconds_until_due() == pytest.approx(s.dt)

    class FakeExecutor:
        def __init__(self) -> None:
            self.waits: list[float] = []

        def spin_once(self, timeout_sec: float) -> None:
            self.waits.append(timeout_sec)
            clock.now += timeout_sec if timeout_sec > 0 else 1e-5  # nothing arrives: the wait runs out

    ex = FakeExecutor()
    spin(ex, lambda: s.k < 50, Ticks(s.seconds_until_due, s.tick))
    assert s.k == 50 and s.counters.late_ticks == 0 and s.counters.dropped_periods == 0
    assert max(ex.waits) <= s.dt + 1e-12
    s.set_paused(True)
    assert s.seconds_until_due() is None
    spin(ex, lambda: len(ex.waits) < 200, Ticks(s.seconds_until_due, s.tick))
    assert ex.waits[-1] == 0.1 and s.k == 50  # paused: only the signal check bounds the wait
