"""Streaming energy bookkeeping from stamped samples (no ROS): what the energy monitor computes.

Power sum u_i phid_i (eq. 22) and the forward velocity (eq. 3) are integrated with the trapezoidal
rule over message stamps. The applied torque jumps at each control stamp t_k: a joint state carries
the torque just before t_k (the old command), the joint command stamped t_k carries u_k, in force
just after. Each interval [t_k, t_k+1] is integrated from u_k phid_k to u(t_k+1-) phid_k+1 when the
command is known (error ~1e-4 at 1 ms), otherwise from the joint states alone (error ~1e-3: the
jump is smeared over the interval). Once commands have been seen, an interval waits up to
``command_wait`` further joint states for its command (results lag by at most that many samples), or,
with ``command_wait=None``, until it arrives: right in lockstep, where every state after the first
exists because the command answering the one before it was applied, and what makes the result
independent of delivery order and timing. In real time some states get no command of their own, so
a live monitor there needs the bounded wait.
With ``energy_source="applied_work"`` the energy is instead the work the simulator itself applied
(its integrator's exact per-period sums, published with the pose at a decimated rate on
/snake/applied_work): exact whatever the timing mode, with cycle boundaries read from the cubic
Hermite curve through the samples and their powers; joint states then only give the power shown.
COT at a pose stamp uses the energy at that same stamp, whatever order the topics are delivered
in. P_avg and v_bar are over the last complete gait cycle [(k-1) T, k T] counted from the first
joint sample (eq. 23); COT = E / (n m g d) (eq. 24) with
d = |p - p(0)|. Only stamps are used, never wall time, so a live run and its replayed bag give the
same numbers.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from dataclasses import dataclass, field

from numpy.typing import ArrayLike

from snake_energy.metrics import GRAVITY, cost_of_transportation, joint_power

# Joint states an interval may wait for the command answering its start when commands may be missing
# (real time). An executor serves ready subscriptions in its own order, so a busy monitor can take
# several states before the commands that arrived between them.
COMMAND_WAIT = 200
ENERGY_SOURCES = ("joint_states", "applied_work")
# s of simulated time one input stream's stamp may run ahead of the other's: far more than any lag the
# monitor's 1 s queues allow, far less than a stamp from another run.
MAX_STAMP_LEAD = 10.0


@dataclass
class CycleAverage:
    """The average of a quantity over one completed gait cycle."""
    cycle: int  # 1-based index of the completed cycle
    t_start: float
    t_end: float
    value: float


@dataclass
class CycleIntegral:
    """Trapezoidal running integral of a sampled signal, with its average over each whole cycle.

    Cycle k spans [origin + (k-1) T, origin + k T]; the integral at a boundary is interpolated
    linearly between the samples around it. Samples must come in stamp order; an older or repeated
    stamp is ignored (returns False from :meth:`add`)."""

    period: float
    origin: float | None = None
    t_last: float | None = None
    y_last: float = 0.0
    total: float = 0.0
    completed: list[CycleAverage] = field(default_factory=list)
    _at_boundary: float = 0.0

    def add(self, t: float, y: float, y_start: float | None = None) -> bool:
        """Sample y at t; ``y_start`` is the signal just after the previous sample (a jump there)."""
        if self.t_last is None:
            return self._first(t, y)
        if t <= self.t_last:
            return False
        before, t_prev = self.total, self.t_last
        start = self.y_last if y_start is None else y_start
        total = before + 0.5 * (start + y) * (t - t_prev)
        self._advance(t, y, total, lambda boundary: before + (boundary - t_prev) / (t - t_prev) * (total - before))
        return True

    def add_integral(self, t: float, total: float, rate: float) -> bool:
        """The integral itself at t (``total``, from a source that integrates exactly) and the signal
        there (``rate``); a cycle boundary between samples is read from the cubic Hermite curve through
        both ends (exact for a cubic integral, so sparse samples cost no accuracy on a smooth signal)."""
        if self.t_last is None:
            self.total = total
            self._at_boundary = total
            return self._first(t, rate)
        if t <= self.t_last:
            return False
        t0, e0, r0 = self.t_last, self.total, self.y_last
        h = t - t0

        def at(boundary: float) -> float:
            s = (boundary - t0) / h
            return ((2 * s**3 - 3 * s**2 + 1) * e0 + (s**3 - 2 * s**2 + s) * h * r0
                    + (-2 * s**3 + 3 * s**2) * total + (s**3 - s**2) * h * rate)

        self._advance(t, rate, total, at)
        return True

    def _first(self, t: float, y: float) -> bool:
        self.t_last, self.y_last = t, y
        if self.origin is None:
            self.origin = t
        return True

    def _advance(self, t: float, y: float, total: float, integral_at) -> None:
        t_prev = self.t_last
        self.total, self.t_last, self.y_last = total, t, y
        origin = self.origin
        assert origin is not None and t_prev is not None, "the first sample sets both"
        while True:
            boundary = origin + (len(self.completed) + 1) * self.period
            if t + 1e-12 < boundary or boundary < t_prev:
                break
            at = integral_at(boundary)
            self.completed.append(CycleAverage(len(self.completed) + 1, boundary - self.period, boundary,
                                               (at - self._at_boundary) / self.period))
            self._at_boundary = at

    @property
    def last_cycle(self) -> CycleAverage | None:
        """The newest completed cycle (None before the first)."""
        return self.completed[-1] if self.completed else None


class EnergyBook:
    """Energy, power, distance, COT and per-cycle P_avg / v_bar of one run."""

    def __init__(self, total_mass: float, period: float, g: float = GRAVITY,
                 command_wait: int | None = COMMAND_WAIT, energy_source: str = "joint_states") -> None:
        if not (total_mass > 0 and period > 0 and math.isfinite(period)):
            raise ValueError(f"total mass and gait period must be > 0, got {total_mass}, {period}")
        if energy_source not in ENERGY_SOURCES:
            raise ValueError(f"energy_source must be one of {', '.join(ENERGY_SOURCES)}, got {energy_source!r}")
        self.energy_source = energy_source
        self._work_origin: float | None = None
        if command_wait is not None and command_wait < 0:
            raise ValueError(f"command_wait must be >= 0 or None (until the command arrives), got {command_wait}")
        self.command_wait = command_wait
        self.total_mass, self.period, self.g = total_mass, period, g
        self.energy_integral = CycleIntegral(period)
        self.forward_integral = CycleIntegral(period)
        self.p0: tuple[float, float] | None = None
        self.distance = 0.0
        self._pending: deque[tuple[float, float, ArrayLike]] = deque()  # (t, power before t, phid)
        self._commands: dict[float, ArrayLike] = {}  # u_k by the stamp of the state it answers
        self._phid_last: ArrayLike | None = None
        # Without a controller on /joint_command nothing is waited for. Whoever sees one publish (the node,
        # from the graph) sets commands_expected: then the first command is waited for too, as a busy
        # monitor can take states before it.
        self.commands_expected = False
        self._newest_command: float | None = None  # commands arrive in stamp order, from one publisher
        self.power = math.nan  # at the latest joint sample (torque just before its stamp)
        self._energy_stamps: deque[float] = deque(maxlen=5000)  # recent joint stamps and the energy there
        self._energy_values: deque[float] = deque(maxlen=5000)
        self._pending_poses: deque[tuple[float, float]] = deque()  # (t, distance) waiting for E(t)
        self.cot_sample: tuple[float, float, float] | None = None  # (t, E(t), COT(t)) of the newest pose
        self._power_stamp: float | None = None
        self._newest_pose: float | None = None
        self._newest_energy: float | None = None
        self.stamps_ahead = 0  # samples refused as stamped beyond the other stream (MAX_STAMP_LEAD)

    def _ahead(self, t: float, other: float | None) -> bool:
        """Whether stamp t lies more than MAX_STAMP_LEAD past the other stream's newest: the simulator
        stamps its energy and its odometry from one clock, so such a sample is from outside this run
        (kept, its stamp would make every later true sample look old)."""
        if other is not None and t > other + MAX_STAMP_LEAD:
            self.stamps_ahead += 1
            return True
        return False

    def add_applied_work(self, t: float, work: float, power: float) -> bool:
        """The simulator's cumulative applied joint work at stamp t (J) and the joint power there (W).
        Used only with energy_source="applied_work"; False if ignored or not new."""
        if self.energy_source != "applied_work" or not (math.isfinite(work) and math.isfinite(power)):
            return False
        if self._ahead(t, self._newest_pose):
            return False
        self._newest_energy = t if self._newest_energy is None else max(t, self._newest_energy)
        if self._work_origin is None:
            self._work_origin = work
            if self.forward_integral.origin is None:
                self.forward_integral.origin = t  # cycles share one clock origin
        if not self.energy_integral.add_integral(t, work - self._work_origin, power):
            return False
        self.power = power
        self._energy_stamps.append(t)
        self._energy_values.append(self.energy_integral.total)
        self._resolve_poses()
        return True

    def add_joint_sample(self, t: float, u: ArrayLike, phid: ArrayLike) -> bool:
        """A joint state (torque in force just before t). False if its stamp is not new."""
        if self._ahead(t, self._newest_pose):
            return False
        self._newest_energy = t if self._newest_energy is None else max(t, self._newest_energy)
        if self.energy_source == "applied_work":  # the power shown; the energy comes from the simulator
            if self._power_stamp is not None and t <= self._power_stamp:
                return False
            self._power_stamp, self.power = t, float(joint_power(u, phid))
            return True
        newest = self._pending[-1][0] if self._pending else self.energy_integral.t_last
        if newest is not None and t <= newest:
            return False
        self.power = float(joint_power(u, phid))
        self._pending.append((t, self.power, phid))
        self._settle()
        return True

    def add_command(self, t: float, u: ArrayLike) -> bool:
        """The torque u_k commanded for the state stamped t (in force just after t)."""
        if self.energy_source == "applied_work":
            return False
        last = self.energy_integral.t_last
        if last is not None and t < last:
            return False
        self._commands[t] = u
        self._newest_command = t if self._newest_command is None else max(t, self._newest_command)
        self._settle()
        return True

    def _settle(self) -> None:
        """Integrate every interval whose start torque is known, or can no longer become known."""
        integral = self.energy_integral
        while self._pending:
            t, p_before, phid = self._pending[0]
            if integral.t_last is None:
                integral.add(t, p_before)
                if self.forward_integral.origin is None:
                    self.forward_integral.origin = integral.origin  # cycles share one clock origin
            else:
                u_k = self._commands.pop(integral.t_last, None)
                waiting = self.command_wait is None or len(self._pending) <= self.command_wait
                # Once a command for a later state has come, the one answering t_last never will (a state
                # the controller never got, or one before its first command).
                newest = self._newest_command
                may_come = self.commands_expected if newest is None else newest <= integral.t_last
                if u_k is None and waiting and may_come:
                    break  # the command answering t_last may still be on its way
                start = None if u_k is None or self._phid_last is None else float(joint_power(u_k, self._phid_last))
                integral.add(t, p_before, y_start=start)
            self._phid_last = phid
            self._pending.popleft()
            self._energy_stamps.append(t)
            self._energy_values.append(integral.total)
        if integral.t_last is not None:
            for stale in [s for s in self._commands if s < integral.t_last]:
                del self._commands[stale]
        self._resolve_poses()

    @property
    def commands_seen(self) -> bool:
        """Whether a joint command has arrived."""
        return self._newest_command is not None

    def energy_at(self, t: float) -> float:
        """Energy at stamp t: at the newest integrated joint stamp not after t (0 before the first)."""
        i = bisect.bisect_right(self._energy_stamps, t)
        return self._energy_values[i - 1] if i else 0.0

    def _resolve_poses(self) -> None:
        last = self.energy_integral.t_last
        while self._pending_poses and last is not None and self._pending_poses[0][0] <= last:
            t, distance = self._pending_poses.popleft()
            energy = self.energy_at(t)
            self.cot_sample = (t, energy, cost_of_transportation(energy, self.total_mass, distance, self.g))

    def add_pose_sample(self, t: float, px: float, py: float, forward_velocity: float) -> bool:
        """An odometry sample (position, forward velocity) at stamp t; False if ignored or not new."""
        if self._ahead(t, self._newest_energy):
            return False
        self._newest_pose = t if self._newest_pose is None else max(t, self._newest_pose)
        if self.p0 is None:
            self.p0 = (px, py)
        ok = self.forward_integral.add(t, forward_velocity)
        if ok:
            self.distance = math.hypot(px - self.p0[0], py - self.p0[1])
            self._pending_poses.append((t, self.distance))
            self._resolve_poses()
        return ok

    @property
    def newest_stamp(self) -> float | None:
        """The newest stamp that both of the simulator's streams (energy and odometry) have reached here;
        None before both have begun. Once it is the loop's last stamp, the figures are final."""
        if self._newest_pose is None or self._newest_energy is None:
            return None
        return min(self._newest_pose, self._newest_energy)

    @property
    def first_stamp(self) -> float | None:
        """Stamp of the first joint state counted: energy, P_avg cycles and COT start there."""
        return self.energy_integral.origin

    @property
    def energy(self) -> float:
        """Joint energy since the first sample, J (eq. 22)."""
        return self.energy_integral.total

    @property
    def cot(self) -> float:
        """COT at the newest pose whose energy is known (eq. 24 with E and d at the same stamp)."""
        if self.cot_sample is not None:
            return self.cot_sample[2]
        return cost_of_transportation(self.energy, self.total_mass, self.distance, self.g)

    @property
    def p_avg(self) -> float:
        """Average power over the last complete gait cycle, W (eq. 23); NaN before one."""
        c = self.energy_integral.last_cycle
        return c.value if c else math.nan

    @property
    def v_bar(self) -> float:
        """Forward velocity over the last complete gait cycle, m/s; NaN before one."""
        c = self.forward_integral.last_cycle
        return c.value if c else math.nan


class GuidanceTrack:
    """The guidance node's /snake/guidance values, streamed (the energy monitor and the bag analysis):
    the cross-track error's final value and its RMS from the first time it is within SETTLED of zero,
    the waypoints reached, the path length."""

    SETTLED = 0.1  # m: from the first cross-track error this small, the RMS counts as "after settling"

    def __init__(self) -> None:
        self.samples = 0
        self.settled_at: float | None = None
        self.square_sum = 0.0
        self.after = 0
        self.last: dict = {}
        self.path_length = math.nan  # m, as the guidance node reports it

    def add(self, t: float, values: dict) -> None:
        """A guidance status at time t: its cross-track error and waypoints."""
        try:
            y = float(values["cross_track_error"])
        except (KeyError, ValueError):
            return
        self.samples += 1
        self.last = values
        try:
            self.path_length = float(values.get("path_length", self.path_length))
        except ValueError:
            pass
        if self.settled_at is None and abs(y) <= self.SETTLED:
            self.settled_at = t
        if self.settled_at is not None:
            self.square_sum += y * y
            self.after += 1

    def energy_per_meter(self, energy: float) -> float:
        """``energy`` per metre of the path, J/m (NaN without a path)."""
        return energy / self.path_length if self.path_length > 0 else math.nan

    def summary(self) -> dict:
        """The path following's figures: final and RMS cross-track error, waypoints, completion."""
        return {"cross_track_final": float(self.last.get("cross_track_error", math.nan)),
                "cross_track_rms": math.sqrt(self.square_sum / self.after) if self.after else math.nan,
                "settled_at": self.settled_at,
                "waypoints_reached": whole_number(self.last.get("waypoints_reached")),
                "path_complete": self.last.get("complete") == "True"}


def whole_number(text: object) -> int:
    """A count another node sent as text ("3"); 0 for anything that is not a whole number ("1.5",
    missing): a malformed field must not stop the monitor or the analysis."""
    try:
        return int(str(text))
    except ValueError:
        return 0
