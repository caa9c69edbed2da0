"""When a steering offset acts on the joint references (the controller node's and path_swim's schedule)."""

import math

import pytest

from snake_control.offset_schedule import OffsetSchedule

P = 0.02  # s between odometry messages


def test_synchronised_answers_act_from_the_state_after_their_odometry():
    s = OffsetSchedule(sync_period=P, rate=100.0)
    assert s.ready(0.0) and not s.ready(0.001) and not s.ready(0.02)  # states after t = 0 need its answer
    assert s.answer(0.0, 0.1) and not s.answer(0.0, 0.3)  # a repeat is ignored
    assert s.ready(0.001) and s.ready(0.02) and not s.ready(0.021)
    assert s.advance(0.0) == 0.0  # the answer to t = 0 does not act at t = 0
    assert s.advance(0.001) == pytest.approx(0.1)  # the next state: slewed at 100 rad/s, 0.1 rad in 1 ms


def test_the_slew_limit_moves_the_offset_in_force_gradually():
    s = OffsetSchedule(rate=1.0)
    s.receive(0.5)
    assert [s.advance(t) for t in (0.1, 0.2, 0.7, 1.0)] == pytest.approx([0.1, 0.2, 0.5, 0.5])
    s.receive(None)  # a rejected offset changes nothing
    assert s.advance(1.1) == pytest.approx(0.5)


def test_a_rejected_answer_still_answers_its_odometry_and_giving_up_applies_what_is_held():
    s = OffsetSchedule(sync_period=P, rate=100.0)
    s.answer(0.0, None)
    assert s.ready(0.02) and s.advance(0.001) == 0.0
    s.answer(0.02, 0.2)
    s.answer(0.04, 0.3)
    s.stop_waiting()
    assert not s.synchronised and s.ready(10.0) and s.target == 0.3


@pytest.mark.parametrize("sync, rate", [(-1.0, 1.0), (math.nan, 1.0), (0.0, 0.0), (0.0, math.inf)])
def test_impossible_settings_are_refused(sync, rate):
    with pytest.raises(ValueError):
        OffsetSchedule(sync, rate)


def test_an_answer_stamped_beyond_the_newest_state_is_implausible():
    schedule = OffsetSchedule(sync_period=0.02)
    assert schedule.plausible(0.0, 0.0) and schedule.plausible(1.02, 1.0)
    assert not schedule.plausible(1e5, 1.0) and not schedule.plausible(float("nan"), 1.0)
    assert OffsetSchedule().plausible(1e5, 1.0)  # unsynchronised: stamps carry no schedule
