"""When a heading controller's joint offset phi_0 acts on the joint references: one schedule for the
controller node and for the ROS-free path swim, so both give the same swim.

A guidance law answers each odometry (stamped t_o, every ``sync_period`` seconds) with an offset. With
``sync_period > 0`` (lockstep) the answer to the odometry at t_o acts from the first state after t_o,
and a state at t is ready to be answered only once the guidance has answered the last odometry before
it; the swim then does not depend on delivery timing. With ``sync_period == 0`` an offset acts from
the next state after it arrives. Either way the offset in force moves towards the latest one by at
most ``rate`` rad/s of state time (:func:`snake_control.guidance.slew`), so phi* never jumps.
"""

from __future__ import annotations

import math
from collections import deque

from snake_control.guidance import JOINT_OFFSET_RATE, slew


class OffsetSchedule:
    """When a joint offset from the guidance acts on the gait, and how fast it may change."""
    def __init__(self, sync_period: float = 0.0, rate: float = JOINT_OFFSET_RATE) -> None:
        if not (math.isfinite(sync_period) and sync_period >= 0):
            raise ValueError(f"joint_offset_sync_period must be >= 0 s, got {sync_period}")
        if not (math.isfinite(rate) and rate > 0):
            raise ValueError(f"joint_offset_rate must be > 0 rad/s, got {rate}")
        self.sync_period = float(sync_period)
        self.rate = float(rate)
        self.in_force = 0.0  # rad, at last_t
        self.target = 0.0  # rad: the latest offset that has taken effect
        self.last_t = 0.0
        self.answered_until = -math.inf  # stamp (s) of the latest odometry answered
        self.answers: deque[tuple[float, float | None]] = deque()  # (odometry stamp, offset or None: rejected)

    @property
    def synchronised(self) -> bool:
        """Whether offsets wait for the odometry stamp they were computed for (lockstep)."""
        return self.sync_period > 0

    def receive(self, value: float | None) -> None:
        """An unstamped offset (None: one that was rejected); it acts from the next state."""
        if value is not None:
            self.target = value

    def plausible(self, odometry_stamp: float, newest_state: float) -> bool:
        """Whether an answer stamped ``odometry_stamp`` can answer an odometry of this run, given the
        newest state seen: the odometry at t_o is published with the state at t_o, which the controller
        has seen or is about to see, so an answer from further ahead than one sync period is no answer
        (held, it would mark every later true answer a repeat, silently ending the synchronisation)."""
        return math.isfinite(odometry_stamp) and (
            not self.synchronised or odometry_stamp <= newest_state + self.sync_period * (1 + 1e-6))

    def answer(self, odometry_stamp: float, value: float | None) -> bool:
        """The guidance's answer to the odometry at ``odometry_stamp`` (None: rejected, but it still
        answers); False for a repeat of an answer already held. Unsynchronised, it acts at once."""
        if not self.synchronised:
            self.receive(value)
            return True
        if odometry_stamp <= self.answered_until:
            return False  # the guidance resends its last answer while the loop is quiet
        self.answers.append((odometry_stamp, value))
        self.answered_until = odometry_stamp
        return True

    def ready(self, t: float) -> bool:
        """Whether the state at ``t`` may be answered: the last odometry before it (they come at 0, P,
        2P, ...) has its answer. Always true unsynchronised."""
        if not self.synchronised or t <= 0:
            return True
        last_odometry = self.sync_period * (math.ceil(t / self.sync_period - 1e-9) - 1)
        return self.answered_until >= last_odometry - 1e-6 * self.sync_period

    def advance(self, t: float) -> float:
        """The offset in force at the state time ``t`` (rad): answers to odometry before ``t`` take
        effect, then the slew limit moves the offset from the previous state's."""
        while self.answers and self.answers[0][0] < t:
            self.receive(self.answers.popleft()[1])
        self.in_force = slew(self.in_force, self.target, self.rate, t - self.last_t)
        self.last_t = t
        return self.in_force

    def stop_waiting(self) -> None:
        """Give up the synchronisation (the guidance went quiet): every answer held takes effect, and
        offsets act as they arrive from now on."""
        self.sync_period = 0.0
        while self.answers:
            self.receive(self.answers.popleft()[1])
