"""The energy measures (eqs. 22-24) and the streaming EnergyBook the monitor and the bag analysis share."""

import math

import numpy as np
import pytest
from support.robots import make

from snake_energy.experiments.swim import SwimOptions, swim
from snake_energy.metrics import (
    MetricError,
    cost_of_transportation,
    cumulative_trapezoid,
    energy_from_samples,
    joint_power,
    sampled_cumulative,
    steady_state_window,
    swim_metrics,
    whole_run_window,
    window_average,
)


def test_joint_power_and_trapezoid():
    assert joint_power([1.0, 2.0], [3.0, -1.0]) == pytest.approx(1.0)
    t = np.linspace(0, 2, 201)
    # u = t, phid = 1 on both joints: power 2t, energy t^2 -> 4 at t = 2 (trapezoid exact for linear).
    u = np.column_stack([t, t])
    assert energy_from_samples(t, u, np.ones_like(u)) == pytest.approx(4.0, rel=1e-12)
    with pytest.raises(MetricError):
        cumulative_trapezoid([0, 2, 1], [0, 0, 0])


def test_cot_synthetic_case_by_hand():
    # 10 links of 0.6597 kg swimming 4 m for 10 J: 10 / (6.597 * 9.81 * 4).
    assert cost_of_transportation(10.0, 6.597, 4.0) == pytest.approx(10.0 / (6.597 * 9.81 * 4.0))
    assert math.isnan(cost_of_transportation(1.0, 1.0, 0.0))


def test_windows_are_whole_cycles():
    assert steady_state_window(10.0, 3.0, 2) == (4.0, 10.0)
    assert steady_state_window(4.0, 3.0, 2) == (1.0, 4.0)
    assert steady_state_window(2.0, 3.0, 2) is None
    assert whole_run_window(10.0, 3.0) == (0.0, 9.0)
    # Average of a running integral of a constant rate.
    assert window_average(lambda t: 2.5 * t, (1.0, 7.0)) == pytest.approx(2.5)
    assert math.isnan(window_average(lambda t: t, None))


def test_swim_metrics_on_synthetic_periodic_power():
    T = 2.0
    # Power 1 + sin(2 pi t / T): average over whole cycles is exactly 1.
    energy = lambda t: t + T / (2 * math.pi) * (1 - math.cos(2 * math.pi * t / T))  # noqa: E731
    m = swim_metrics(energy_at=energy, forward_distance_at=lambda t: 0.2 * t, end_time=9.0, reached=True, distance=1.8,
                     period=T, total_mass=2.0, heading_change=0.0, steady_cycles=2)
    assert m.p_avg == pytest.approx(1.0) and m.p_avg_whole_run == pytest.approx(1.0)
    assert m.v_bar == pytest.approx(0.2)
    assert m.cot == pytest.approx(energy(9.0) / (2.0 * 9.81 * 1.8))


def test_in_ode_energy_agrees_with_trapezoid_on_sampled_data():
    model, ctrl = make(5, omega=90, delta=30)
    r = swim(model, ctrl, SwimOptions(distance=100.0, t_max=8.0, rtol=1e-8, atol=1e-8, dense_output=True))
    lay = model.layout
    t = np.linspace(0.0, 8.0, 32001)
    Y = r.sol(t)
    D = model.mats.D
    phi, phid = D @ Y[lay.theta], D @ Y[lay.theta_dot]
    u = np.array([ctrl.torque(tk, phi[:, k], phid[:, k]) for k, tk in enumerate(t)])
    e_trap = energy_from_samples(t, u, phid.T)
    assert e_trap == pytest.approx(Y[lay.energy, -1], rel=1e-5)
    p_trap = window_average(sampled_cumulative(t, cumulative_trapezoid(t, joint_power(u, phid.T))), (4.0, 8.0))
    assert p_trap == pytest.approx((r.sol(8.0)[lay.energy] - r.sol(4.0)[lay.energy]) / 4.0, rel=1e-5)


def _jumping_torque(steps: int = 400, dt: float = 0.01):
    """Torque linear inside each period, jumping at every stamp, on a single joint with phid = 1."""
    rng = np.random.default_rng(3)
    a, b = rng.uniform(0.5, 1.5, steps), rng.uniform(-20, 20, steps)
    exact = float(np.sum((a + 0.5 * b * dt) * dt))
    t = dt * np.arange(steps + 1)
    before = np.concatenate([[0.0], a + b * dt])  # torque just before each stamp
    return t, a, before, exact


def test_energy_book_uses_the_commanded_torque_after_each_jump():
    from snake_energy.monitor import EnergyBook

    t, a, before, exact = _jumping_torque()
    paired, states_only, reordered = EnergyBook(1.0, 1.0), EnergyBook(1.0, 1.0), EnergyBook(1.0, 1.0)
    for k in range(len(t)):
        paired.add_joint_sample(t[k], [before[k]], [1.0])
        states_only.add_joint_sample(t[k], [before[k]], [1.0])
        if k < len(a):
            paired.add_command(t[k], [a[k]])
    # Delivery order across topics is not guaranteed (executor, replay): state k+1 before command k.
    reordered.add_command(-1.0, [0.0])  # a controller is known to be there (its first command came)
    reordered.add_joint_sample(t[0], [before[0]], [1.0])
    for k in range(len(a)):
        reordered.add_joint_sample(t[k + 1], [before[k + 1]], [1.0])
        reordered.add_command(t[k], [a[k]])
    assert paired.energy == pytest.approx(exact, rel=1e-12)
    assert reordered.energy == pytest.approx(exact, rel=1e-12)
    # Without commands the jump is smeared over each interval: a visible bias, one sample behind.
    assert abs(states_only.energy - exact) > 1e-3 * exact
    assert len(paired.energy_integral.completed) == 4 and paired.p_avg == pytest.approx(
        float(np.sum((a[300:400] + 0.5 * (before[301:401] - a[300:400])) * 0.01)), rel=1e-12)


def test_energy_book_ignores_old_and_repeated_stamps():
    from snake_energy.monitor import EnergyBook

    book = EnergyBook(2.0, 1.0)
    assert book.add_joint_sample(0.0, [1.0], [1.0])
    assert book.add_command(0.0, [1.0])
    assert book.add_joint_sample(0.5, [1.0], [1.0])
    assert not book.add_joint_sample(0.5, [5.0], [1.0])  # a resend
    assert not book.add_joint_sample(0.25, [5.0], [1.0])
    assert not book.add_command(-1.0, [9.0])
    assert book.energy == pytest.approx(0.5)
    with pytest.raises(ValueError):
        EnergyBook(0.0, 1.0)


def test_energy_book_is_independent_of_delivery_order():
    from snake_energy.monitor import EnergyBook

    t, a, before, _ = _jumping_torque(steps=200)
    events = []
    for k in range(len(t)):
        events.append(("state", k))
        if k < len(a):
            events.append(("command", k))
        if k % 20 == 0:
            events.append(("pose", k))
    rng = np.random.default_rng(5)
    results = []
    for order in range(4):
        shuffled = list(events)
        if order:  # a command or pose may overtake the state before it, never by more than one state
            i = 0
            while i < len(shuffled) - 1:
                if shuffled[i][0] == "state" and shuffled[i + 1][0] != "state" and rng.random() < 0.5:
                    shuffled[i], shuffled[i + 1] = shuffled[i + 1], shuffled[i]
                    i += 1
                i += 1
        book = EnergyBook(1.0, 1.0)
        for kind, k in shuffled:
            if kind == "state":
                book.add_joint_sample(t[k], [before[k]], [1.0])
            elif kind == "command":
                book.add_command(t[k], [a[k]])
            else:
                book.add_pose_sample(t[k], 0.01 * k, 0.0, 0.1)
        results.append((book.energy, book.cot, book.p_avg, book.cot_sample[0]))
    assert all(r == results[0] for r in results[1:]), results
    assert results[0][3] == t[200]  # COT at the last pose, with the energy at that same stamp


def _feed_with_late_commands(book, t, a, before, late: int) -> None:
    """Joint states (torque ``before`` in force before each t) with each command ``late`` states behind."""
    for k in range(len(t)):
        book.add_joint_sample(t[k], [before[k]], [1.0])
        if k >= late:
            book.add_command(t[k - late], [a[k - late]])
    for k in range(len(t) - late, len(a)):
        book.add_command(t[k], [a[k]])


def test_lockstep_wait_makes_energy_independent_of_how_late_commands_arrive():
    from snake_energy.monitor import COMMAND_WAIT, EnergyBook

    t, a, before, exact = _jumping_torque()
    late = COMMAND_WAIT + 50  # a monitor whose command subscription lags its joint states that far
    unbounded, bounded = EnergyBook(1.0, 1.0, command_wait=None), EnergyBook(1.0, 1.0)
    for book in (unbounded, bounded):
        book.add_command(-1.0, [0.0])
        _feed_with_late_commands(book, t, a, before, late)
    assert unbounded.energy == pytest.approx(exact, rel=1e-12)  # every interval paired with its command
    assert abs(bounded.energy - exact) > 1e-4 * exact  # the bounded wait fell back to the states alone
    with pytest.raises(ValueError, match="command_wait"):
        EnergyBook(1.0, 1.0, command_wait=-1)


def test_a_book_that_expects_commands_waits_for_the_first_one_too():
    from snake_energy.monitor import EnergyBook

    t, a, before, exact = _jumping_torque()
    burst = 40  # states a monitor still starting up takes before the first command
    expecting, unaware = EnergyBook(1.0, 1.0, command_wait=None), EnergyBook(1.0, 1.0, command_wait=None)
    expecting.commands_expected = True  # the node saw a controller publish /joint_command
    for book in (expecting, unaware):
        _feed_with_late_commands(book, t, a, before, burst)
    assert expecting.energy == pytest.approx(exact, rel=1e-12)
    assert abs(unaware.energy - exact) > 1e-4 * exact  # no controller known: the first states alone
    # States the controller never got (a bus's latency at the start) get no command: the first command,
    # for a later state, says so, and the book goes on without theirs.
    latent = EnergyBook(1.0, 1.0, command_wait=None)
    latent.commands_expected = True
    for stamp in (0.0, 0.1, 0.2):
        latent.add_joint_sample(stamp, [1.0], [1.0])
    assert latent.energy == 0.0  # waiting for the command answering t = 0
    latent.add_command(0.1, [1.0])
    assert latent.energy == pytest.approx(0.2)


def test_energy_book_says_where_it_started_counting():
    from snake_energy.monitor import EnergyBook

    book = EnergyBook(1.0, 1.0)
    assert book.first_stamp is None
    book.add_joint_sample(3.25, [1.0], [1.0])  # a monitor or a recording that joined at t = 3.25 s
    book.add_joint_sample(3.5, [1.0], [1.0])
    assert book.first_stamp == 3.25 and book.energy == pytest.approx(0.25)


def test_energy_book_from_applied_work_reads_cycle_boundaries_off_the_hermite_curve():
    from snake_energy.monitor import EnergyBook

    # E(t) = t + 0.3 sin(2 t): sampled every 20 ms (the pose rate) with its power dE/dt.
    energy = lambda t: t + 0.3 * math.sin(2 * t)  # noqa: E731
    power = lambda t: 1 + 0.6 * math.cos(2 * t)  # noqa: E731
    period = 0.517  # boundaries fall between samples
    book = EnergyBook(1.0, period, energy_source="applied_work")
    for k in range(300):
        t = 0.02 * k
        assert book.add_applied_work(t, 5.0 + energy(t), power(t))  # the work before the monitor joined is not counted
        assert book.add_joint_sample(t, [9.0], [9.0])  # shown power only, never counted
        assert not book.add_command(t, [9.0])
    assert book.energy == pytest.approx(energy(0.02 * 299), rel=1e-12)
    cycles = book.energy_integral.completed
    assert len(cycles) == 11 and book.power == 81.0
    for c in cycles:
        assert c.value == pytest.approx((energy(c.t_end) - energy(c.t_start)) / period, rel=1e-8)
    assert not book.add_applied_work(0.5, 1.0, 1.0) and not book.add_applied_work(7.0, math.nan, 1.0)
    with pytest.raises(ValueError, match="energy_source"):
        EnergyBook(1.0, 1.0, energy_source="guess")


def test_a_malformed_guidance_field_is_read_as_nothing_not_a_crash():
    from snake_energy.monitor import GuidanceTrack, whole_number

    assert whole_number("3") == 3 and whole_number("1.5") == 0 and whole_number(None) == 0
    track = GuidanceTrack()
    track.add(0.0, {"cross_track_error": "0.1", "waypoints_reached": "1.5", "path_length": "2.0"})
    track.add(0.1, {"cross_track_error": "not a number", "waypoints_reached": "x"})
    assert track.summary()["waypoints_reached"] == 0


def test_a_sample_stamped_far_beyond_the_other_stream_is_refused_and_the_run_goes_on():
    from snake_energy.monitor import MAX_STAMP_LEAD, EnergyBook

    book = EnergyBook(10.0, 1.0, energy_source="applied_work")
    for k in range(3):
        assert book.add_pose_sample(0.02 * k, 0.01 * k, 0.0, 0.5)
        assert book.add_applied_work(0.02 * k, 0.1 * k, 5.0)
    assert not book.add_applied_work(1e5, -1000.0, 0.0)  # one stray message from another clock
    assert not book.add_pose_sample(0.04 + 2 * MAX_STAMP_LEAD, 9.0, 9.0, 0.5)
    assert book.stamps_ahead == 2
    assert book.add_applied_work(0.06, 0.3, 5.0) and book.add_pose_sample(0.06, 0.03, 0.0, 0.5)
    assert book.energy == pytest.approx(0.3) and book.distance == pytest.approx(0.03)


def test_the_newest_stamp_is_where_both_streams_have_reached():
    from snake_energy.monitor import EnergyBook

    book = EnergyBook(total_mass=1.0, period=1.0, energy_source="applied_work")
    assert book.newest_stamp is None
    book.add_applied_work(0.0, 0.0, 0.0)
    assert book.newest_stamp is None  # no odometry yet
    book.add_pose_sample(0.0, 0.0, 0.0, 0.0)
    book.add_applied_work(0.02, 0.1, 1.0)
    assert book.newest_stamp == 0.0
    book.add_pose_sample(0.04, 0.01, 0.0, 0.1)
    assert book.newest_stamp == 0.02
