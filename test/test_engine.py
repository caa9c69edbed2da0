"""The session's parts, each alone: the plant, the real-time clock, the bus and the rules."""

import math

import numpy as np
import pytest
from support.robots import make

from snake_energy.experiments.swim import initial_state
from snake_sim.engine.bus import Bus
from snake_sim.engine.diagnostics import Counters
from snake_sim.engine.imperfections import DelayLine, Imperfections, StateChannel
from snake_sim.engine.plant import Plant
from snake_sim.engine.realtime import MAX_BEHIND, MAX_CATCH_UP, RealtimeClock
from snake_sim.engine.rules import SessionRules
from snake_sim.engine.simulator_config import SimulatorConfig
from snake_sim.node_params import parameters
from snake_sim.physics.fixed_step import FixedStepIntegrator
from snake_sim.physics.servo import JointCommand

DT_NS = 1_000_000


@pytest.fixture(scope="module")
def robot():
    model, ctrl = make(5)
    return model, ctrl, initial_state(model, ctrl)


def test_the_plant_advances_keeps_a_bounded_history_and_restarts(robot):
    model, ctrl, x0 = robot
    plant = Plant(model, FixedStepIntegrator(model), x0, DT_NS, history_periods=3, keeps_history=True)
    for _ in range(5):
        plant.advance(ctrl.command(plant.t, *plant.joints()), None)
    assert plant.k == 5 and list(plant.history) == [3 * DT_NS, 4 * DT_NS, 5 * DT_NS]
    assert plant.applied_work != 0.0 and plant.distance() > 0.0
    late = plant.advance(JointCommand.pure_torque(np.zeros(model.n - 1)), 3 * DT_NS)  # anchored at t_3
    assert late.work == plant.last_step.work
    plant.restart()
    np.testing.assert_array_equal(plant.x, x0)
    assert plant.k == 6 and list(plant.history) == [6 * DT_NS] and plant.distance() == 0.0


@pytest.mark.parametrize("dt_ns", [0, -1, 1.5, True])
def test_the_plant_refuses_a_period_that_is_not_a_positive_whole_nanosecond(robot, dt_ns):
    model, _, x0 = robot
    with pytest.raises(ValueError, match="positive whole number of nanoseconds"):
        Plant(model, FixedStepIntegrator(model), x0, dt_ns, 10, False)


def test_the_realtime_clock_counts_lateness_catches_up_and_drops_what_is_too_far_behind():
    now = [10.0]
    clock = RealtimeClock(0.001, lambda: now[0])
    counters = Counters()
    assert clock.periods_due(0, counters) == 0 and counters.lateness_count == 0
    now[0] += 0.0015
    assert clock.periods_due(0, counters) == 1 and counters.late_ticks == 0
    now[0] += 0.02  # 20 periods behind: catch up at most MAX_CATCH_UP per tick
    assert clock.periods_due(1, counters) == MAX_CATCH_UP and counters.late_ticks == 1
    start = clock.wall_start
    now[0] += 2 * MAX_BEHIND
    due = clock.periods_due(11, counters)
    assert due == MAX_CATCH_UP and counters.dropped_periods > 0
    assert clock.wall_start == pytest.approx(start + counters.dropped_periods * 0.001)  # simulated time slipped
    clock.resume(5)
    assert clock.seconds_until_due(5) == pytest.approx(0.001)


def test_the_bus_waits_only_in_lockstep_with_latency_or_loss(robot):
    model, _, x0 = robot
    imperfections = Imperfections(state_latency=2, seed=1)
    state_rng, _ = imperfections.generators()
    assert not Bus(None, None, lockstep=True).waits
    assert not Bus(StateChannel(imperfections, state_rng), None, lockstep=False).waits
    bus = Bus(StateChannel(imperfections, state_rng), None, lockstep=True)
    assert bus.waits and Bus(None, DelayLine(1, 0, 0.0, np.random.default_rng(0)), lockstep=True).waits
    plant = Plant(model, FixedStepIntegrator(model), x0, DT_NS, 10, True)
    bus.measure(plant)
    assert bus.take_outbox() == [] and not bus.unanswered  # two periods of latency: nothing yet
    for _ in range(2):
        plant.advance(JointCommand.pure_torque(np.zeros(model.n - 1)), None)
        bus.measure(plant)
    delivered = bus.take_outbox()
    assert [d[0] for d in delivered] == [0] and bus.awaiting == 0 and bus.unanswered


def test_the_session_rules_are_declared_once_and_checked_together():
    with pytest.raises(ValueError, match="mode must be one of: lockstep, realtime"):
        SessionRules(mode="bogus")
    with pytest.raises(ValueError, match="command_timeout <= stall_error_after"):
        SessionRules(command_timeout=5.0, stall_error_after=1.0)
    with pytest.raises(ValueError, match="stop_distance must be >= 0"):
        SessionRules(stop_distance=math.nan)
    rules = {f.name: info for f, info in parameters(SessionRules)}
    config = {f.name: info for f, info in parameters(SimulatorConfig)}
    for name, own in (("mode", "mode"), ("stop_distance", "stop_distance"), ("command_timeout", "command_timeout"),
                      ("stall_error_after", "stall_error_after"), ("command_timeout_action", "timeout_action")):
        assert config[name] is rules[own], name  # the very same declaration, not a copy of it
