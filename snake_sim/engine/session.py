"""The one stepping loop: a ROS-free simulation session that every way of running the robot goes through.

In the spirit of dm_control's ``Environment.step``: the session owns the state, the step counter
and its stamps, the command in force, the history of recent states that late real-time commands
are anchored at, the stop condition, pause and reset, and the counters and timing statistics.
:func:`run_sampled`, the simulator node and the fidelity benchmark all step
through :meth:`SimulationSession.step`. The node only turns messages into calls and events into
messages; tests drive the session directly, with a fake clock for real time.

Timing modes:

- ``lockstep``: the state stamped t_k is answered by the command stamped t_k, which advances the
  session one period (:meth:`offer`); any other stamp is stale.
- ``realtime``: :meth:`tick` advances as many periods as the clock says are due, under the newest
  command held; a command answers a state already passed, so it is anchored at that state
  (:class:`~snake_sim.physics.servo.CommandAnchor`). Behind schedule (a stalled machine), each tick catches
  up at most ``MAX_CATCH_UP`` periods, so commands and services are served in between; more than
  ``MAX_BEHIND`` seconds behind, the rest are dropped and simulated time slips.

The session tells its owner what happened through a listener called with a :class:`Event`.
"""

from __future__ import annotations

import enum
import math
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from snake_sim.engine.imperfections import DelayLine, StateChannel
from snake_sim.engine.lateness import LatenessWindow
from snake_sim.physics.fixed_step import FixedStepIntegrator, SimulationDiverged, StepResult
from snake_sim.physics.model import SnakeModel
from snake_sim.physics.servo import CommandAnchor, JointCommand, ServoSetpoint
from snake_sim.stamps import stamp_seconds

Array = NDArray[np.float64]
MODES = ("lockstep", "realtime")
HISTORY_PERIODS = 2000  # states kept to anchor late real-time commands (2 s at 1 ms)
TIMEOUT_ACTIONS = ("hold", "hold_position", "zero_torque")  # real time, after command_timeout without a command
MAX_CATCH_UP = 10  # periods one real-time tick may advance (the next tick, due at once, goes on)
# s a real-time run may fall behind its schedule and still catch up every period: a shared virtual
# machine stalls whole for tens of milliseconds a few times a minute, longer than MAX_CATCH_UP periods.
MAX_BEHIND = 0.25
LATENESS_WINDOW = 60_000  # ticks whose lateness the percentiles cover (a minute at 1 kHz)
RESEND_AFTER = 0.2  # s: lockstep resends the state a command has not answered (a late controller)


class Event(enum.Enum):
    STEPPED = "stepped"  # one period advanced: publish the new state
    RESEND = "resend"  # publish the current state again (someone may have missed it)
    UNANSWERED = "unanswered"  # the state again for a controller that has not answered it (lockstep)
    REACHED = "reached"  # the stop distance was reached: the session paused itself
    FAILED = "failed"  # the integration diverged: the session stopped (``failed`` says why)


@dataclass
class Counters:
    steps: int = 0
    stale: int = 0  # commands answering no state this session can use
    timeouts: int = 0  # lockstep watchdog periods without a command
    late_ticks: int = 0  # real-time ticks that had to catch up more than one period
    dropped_periods: int = 0  # periods given up on because the simulator was too far behind
    saturated: int = 0  # periods that ended with the motors' limits cutting a servo's demand
    at_stop: int = 0  # periods that ended with a joint in its mechanical stop
    max_lateness: float = 0.0
    lateness_sum: float = 0.0
    lateness_count: int = 0

    @property
    def mean_lateness(self) -> float:
        return self.lateness_sum / self.lateness_count if self.lateness_count else 0.0


@dataclass(frozen=True)
class Diagnosis:
    level: str  # "ok" | "warn" | "error"
    message: str
    values: dict[str, str] = field(default_factory=dict)


class SimulationSession:
    """A robot advanced one control period at a time under joint commands."""

    def __init__(
        self, model: SnakeModel, integrator: FixedStepIntegrator, x0: Array, dt_ns: int, mode: str = "lockstep",
        kp: Array | None = None, kd: Array | None = None, stop_distance: float = 0.0, start_paused: bool = False,
        command_timeout: float = 1.0, stall_error_after: float = 10.0,
        listener: Callable[[Event], None] | None = None,
        clock: Callable[[], float] = time.monotonic, history_periods: int = HISTORY_PERIODS,
        command_delay: DelayLine | None = None, timeout_action: str = "hold",
        sensors: StateChannel | None = None,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
        if isinstance(dt_ns, bool) or not isinstance(dt_ns, int) or dt_ns <= 0:
            raise ValueError(f"control period must be a positive whole number of nanoseconds, got {dt_ns!r}")
        x0 = np.array(x0, dtype=float)
        if x0.shape != (model.layout.size,) or not np.all(np.isfinite(x0)):
            raise ValueError(f"initial state must be {model.layout.size} finite values")
        self.model, self.integrator, self.mode = model, integrator, mode
        self._limited = model.params.joints_limited
        self.dt_ns = dt_ns
        self.dt = dt_ns * 1e-9
        self.x0 = x0
        self.stop_distance = float(stop_distance)
        if not 0 < command_timeout <= stall_error_after:
            raise ValueError(f"need 0 < command_timeout <= stall_error_after, got {command_timeout}, "
                             f"{stall_error_after}")
        self.command_timeout = float(command_timeout)
        self.stall_error_after = float(stall_error_after)
        if timeout_action not in TIMEOUT_ACTIONS:
            raise ValueError(f"timeout_action must be one of {TIMEOUT_ACTIONS}, got {timeout_action!r}")
        self.command_delay = command_delay  # the bus between the controller and the joints
        # What the sensors and the bus deliver of each state (None: the true state, at once). In lockstep
        # with a bus the session waits for the answer to the newest state delivered, and a period in
        # which none is delivered (latency, loss) runs on the command in force: the same seed, the same run.
        self.sensors = sensors
        states_delayed = sensors is not None and sensors.imp.states_delayed
        self.bus = mode == "lockstep" and (command_delay is not None or states_delayed)
        self.outbox: list[tuple] = []  # measured states to publish: (stamp ns, phi, phid, effort)
        self.awaiting = 0  # lockstep with a bus: the stamp of the newest state delivered
        self.unanswered = False  # lockstep with a bus: whether that state still waits for its answer
        self.pending: tuple | None = None  # lockstep with a bus: an answer that came while paused
        self.timeout_action = timeout_action  # real time: what the joints do when commands stop
        self.timed_out = False
        self.listener = listener or (lambda _event: None)
        self.clock = clock
        self.history_periods = history_periods
        joints = model.n - 1
        self.k = 0
        self.x = x0.copy()
        self._joints_of: Array | None = None
        position = model.layout.position
        self._position = (position.start, position.start + 1)
        self.set_gains(np.full(joints, 1.0) if kp is None else kp, np.full(joints, 1.0) if kd is None else kd)
        self.zero_command = JointCommand.pure_torque(np.zeros(joints))
        self.counters = Counters()
        self.lateness = LatenessWindow(LATENESS_WINDOW)  # per real-time tick, for percentiles
        self.physics_seconds = 0.0
        self.applied_work = 0.0  # J: joint work of every period stepped (resets do not undo it)
        self.paused = bool(start_paused)  # so that late subscribers (recorders, tests) see t = 0
        # waiting_since: when the session last advanced (or was released or reset); resends do not move it.
        self.wall_start = self.waiting_since = self._last_resend = self._last_diagnosis = clock()
        self.last_command_wall = self.wall_start
        self._diagnosed_steps = self._diagnosed_dropped = 0
        self._restart()

    def _restart(self) -> None:
        self.x = self.x0.copy()
        self.effort = np.zeros(self.model.n - 1)  # torque in force just before the current stamp
        self.last_step: StepResult | None = None
        self.failed: str | None = None
        self.reached = False
        # lockstep: answers the current stamp; real time: in force
        self.held: JointCommand | ServoSetpoint | None = None
        self.held_answers: int | None = None  # real time: the stamp of the state ``held`` answers
        self.history: OrderedDict[int, tuple[Array, Array]] = OrderedDict()
        if self.command_delay is not None:
            self.command_delay.clear()  # commands on the bus answer states that no longer exist
        self._remember()
        if self.sensors is not None:
            self.sensors.line.clear()
            self.outbox = []
            self.pending = None
            self._measure()

    # --- where the session is ---------------------------------------------------------------------
    @property
    def last_work(self) -> float:
        """The joint work of the last period advanced, J (0 before the first)."""
        return 0.0 if self.last_step is None else self.last_step.work

    @property
    def stamp_ns(self) -> int:
        return self.k * self.dt_ns

    @property
    def t(self) -> float:
        return stamp_seconds(self.stamp_ns)

    def joints(self) -> tuple[Array, Array]:
        """(phi, phid) of the current state (computed once per state: each period's publication, its
        command and its bookkeeping all ask)."""
        if self._joints_of is not self.x:  # x is replaced, never changed in place
            self._joints, self._joints_of = self.model.joints(self.x), self.x
        return self._joints

    def power(self) -> float:
        """Joint power at the current stamp, W (the torque in force just before it, eq. 22)."""
        return float(self.effort @ self.joints()[1])

    def distance(self) -> float:
        """How far the CM has moved from the initial state."""
        px, py = self._position
        return math.hypot(float(self.x[px] - self.x0[px]), float(self.x[py] - self.x0[py]))

    def _measure(self) -> None:
        """The current state through the sensors and the bus, into the outbox."""
        if self.sensors is None:
            return
        delivered = self.sensors.send(self.k, self.stamp_ns, *self.joints(), self.effort)
        self.outbox.extend(delivered)
        if delivered:
            self.awaiting, self.unanswered = delivered[-1][0], True

    def take_outbox(self) -> list[tuple]:
        """The measured states delivered since the last call (for the node to publish), oldest first."""
        out, self.outbox = self.outbox, []
        return out

    def _remember(self) -> None:
        if self.mode == "realtime" or self.bus:
            self.history[self.stamp_ns] = self.joints()
            while len(self.history) > self.history_periods:
                self.history.popitem(last=False)

    # --- stepping ---------------------------------------------------------------------------------
    def step(self, command: JointCommand, answers: int | None = None) -> Event:
        """Advance one control period under ``command``; ``answers`` is the stamp of the (older) state it
        was computed from. Returns and reports STEPPED, REACHED or FAILED."""
        if answers is not None and answers != self.stamp_ns:
            phi, phid = self.history[answers]
            anchor = CommandAnchor(age=(self.stamp_ns - answers) * 1e-9, phi=phi, phid=phid)
        else:  # the command answers this very state
            anchor = CommandAnchor(0.0, *self.joints())
        start = time.perf_counter()
        try:
            result = self.integrator.step(self.x, self.dt, command, anchor, self.effort)
        except SimulationDiverged as exc:
            self.failed = str(exc)
            return self._report(Event.FAILED)
        self.physics_seconds += time.perf_counter() - start
        self.x, self.effort, self.last_step = result.x, result.effort, result
        self.applied_work += result.work
        self.counters.saturated += result.limited
        self.counters.at_stop += result.at_stop
        self.k += 1
        self.counters.steps += 1
        self.waiting_since = self.clock()
        self._remember()
        self._measure()
        if self.stop_distance > 0 and self.distance() >= self.stop_distance:
            self.reached = self.paused = True
            return self._report(Event.REACHED)
        return self._report(Event.STEPPED)

    def _report(self, event: Event) -> Event:
        self.listener(event)
        return event

    def offer(self, command: JointCommand | ServoSetpoint, stamp_ns: int) -> bool:
        """A joint command answering the state stamped ``stamp_ns``; False if it was counted as stale.

        Lockstep: the answer to the current state advances the session (or waits while paused).
        Real time: the newest answer to a remembered state is held until a newer one arrives."""
        if self.mode == "realtime":
            return self._receive(command, stamp_ns)
        if self.bus:
            if stamp_ns != self.awaiting or not self.unanswered:
                self.counters.stale += 1  # an answer to a state the bus has delivered a newer one since
                return False
            self.unanswered = False
            if self.paused or self.failed:
                self.pending = (command, stamp_ns)
            else:
                self._bus_step(command, stamp_ns)
            return True
        if stamp_ns != self.stamp_ns:
            self.counters.stale += 1  # an answer to a state already advanced past (e.g. a resend)
            return False
        if self.paused or self.failed:
            self.held = command
        else:
            self.step(self._command_now(command))
        return True

    @property
    def newest_stamp(self) -> int:
        """Lockstep: the stamp an answer must carry (the newest state delivered; the current one without
        a bus). A ros2_control command answers whatever state was last sent."""
        return self.awaiting if self.bus else self.stamp_ns

    def _command_now(self, command: JointCommand | ServoSetpoint) -> JointCommand:
        """The period's command: joint targets become the servo command from the state at its start."""
        return command.at(*self.joints()) if isinstance(command, ServoSetpoint) else command

    def _bus_step(self, command: JointCommand | ServoSetpoint, stamp_ns: int) -> None:
        """Lockstep with a bus: the answer to the newest delivered state goes onto the command bus; the
        periods run on the command in force until the bus delivers another state to answer."""
        self.last_command_wall = self.clock()
        if self.command_delay is not None:
            self.command_delay.push(self.k, (command, stamp_ns))
        else:
            self.held, self.held_answers = command, stamp_ns
        self._bus_run()

    def _bus_run(self) -> None:
        """Lockstep with a bus: step on the command in force until a state is delivered to answer."""
        while not (self.paused or self.failed):
            if self.command_delay is not None:
                for due, answers in self.command_delay.due(self.k):
                    self.held, self.held_answers = due, answers
            command = self.held or self.zero_command
            # A torque answers its state (anchored there); joint targets act from each period's own state.
            answers = (self.held_answers if self.held_answers in self.history and not isinstance(command, ServoSetpoint)
                       else None)
            if self.step(self._command_now(command), answers) is not Event.STEPPED:
                return
            if self.unanswered:
                return  # a state is out: wait for its answer

    def _hold(self, command: JointCommand | ServoSetpoint, stamp_ns: int | None) -> bool:
        """Real time: keep ``command`` in force if it is the newest answer (``stamp_ns`` None: a target
        that answers no particular state)."""
        if stamp_ns is None:
            self.held, self.held_answers = command, None
            return True
        if stamp_ns not in self.history:
            self.counters.stale += 1  # answers no state we remember: cannot anchor it
            return False
        if self.held_answers is None or stamp_ns > self.held_answers:
            self.held, self.held_answers = command, stamp_ns
        return True

    def _receive(self, command: JointCommand | ServoSetpoint, stamp_ns: int | None) -> bool:
        """Real time: a command arrives; onto the bus, or held at once."""
        self.last_command_wall, self.timed_out = self.clock(), False
        if self.command_delay is not None:
            self.command_delay.push(self.k, (command, stamp_ns))
            return True
        return self._hold(command, stamp_ns)

    def hold_setpoint(self, setpoint: ServoSetpoint) -> None:
        """Real time: joint targets (ros2_control's position, velocity or effort interfaces) in force
        until the next; each period's command is computed from the state at its start."""
        self._receive(setpoint, None)

    def hold_torque(self, effort: Array) -> None:
        """A pure torque command (ros2_control's effort interface), in force until the next command."""
        self._receive(JointCommand.pure_torque(effort), None)

    def _before_period(self) -> None:
        """Real time, before each period: the commands the bus delivers now, then the timeout action."""
        if self.command_delay is not None:
            for command, stamp_ns in self.command_delay.due(self.k):
                self._hold(command, stamp_ns)
        if (self.timeout_action != "hold" and not self.timed_out
                and self.clock() - self.last_command_wall > self.command_timeout):
            self.timed_out = True
            self.counters.timeouts += 1
            joints = self.model.n - 1
            if self.timeout_action == "zero_torque":
                self.held = self.zero_command
            else:  # hold_position: the joint servos keep the angles the commands left
                phi, _ = self.joints()
                self.held = ServoSetpoint(position=phi.copy(), velocity=np.zeros(joints), effort=np.zeros(joints),
                                          kp=self.kp, kd=self.kd, kv=self.kd)
            self.held_answers = None

    def tick(self) -> int:
        """Real time: advance the periods now due (at most MAX_CATCH_UP; more than MAX_BEHIND behind, the
        excess is dropped); returns how many were advanced."""
        if self.paused or self.failed:
            return 0
        elapsed = self.clock() - self.wall_start
        behind = int(elapsed / self.dt) - self.k
        if behind <= 0:
            return 0
        c = self.counters
        lateness = elapsed - (self.k + 1) * self.dt
        c.max_lateness = max(c.max_lateness, lateness)
        c.lateness_sum += max(lateness, 0.0)
        c.lateness_count += 1
        self.lateness.add(max(lateness, 0.0))
        if behind > 1:
            c.late_ticks += 1
        owed = max(1, int(MAX_BEHIND / self.dt))
        if behind > owed:
            c.dropped_periods += behind - owed
            self.wall_start += (behind - owed) * self.dt  # simulated time slips
            behind = owed
        advanced = 0
        for _ in range(min(behind, MAX_CATCH_UP)):
            self._before_period()
            command = self.held or self.zero_command
            if self.held_answers is not None and self.held_answers not in self.history:
                break  # a reset dropped the state it answers
            if self.step(self._command_now(command), self.held_answers) is Event.FAILED:
                return advanced
            advanced += 1
        return advanced

    def seconds_until_due(self) -> float | None:
        """Real time: wall seconds until the next period is due (<= 0: due now); None when nothing is
        scheduled (lockstep, paused, failed)."""
        if self.mode != "realtime" or self.paused or self.failed:
            return None
        return self.wall_start + (self.k + 1) * self.dt - self.clock()

    def watchdog(self) -> float | None:
        """Lockstep: seconds waited for a command when over the timeout (counted), else None; resends
        the state a command has not answered every RESEND_AFTER (a controller that started late). With
        a bus and no state delivered to answer (latency at the start, a lost state), it runs on."""
        if self.paused or self.failed:
            return None
        if self.bus and not self.unanswered:
            self._bus_run()
            return None
        now = self.clock()
        waited = now - self.waiting_since
        timed_out = waited > self.command_timeout
        if timed_out:
            self.counters.timeouts += 1
        if now - max(self.waiting_since, self._last_resend) > RESEND_AFTER:
            self._last_resend = now
            self._report(Event.UNANSWERED)
        return waited if timed_out else None

    # --- control ----------------------------------------------------------------------------------
    def set_gains(self, kp: Array, kd: Array) -> None:
        """The servo gains that joint commands from the controller carry; all must be finite and > 0."""
        kp, kd = np.asarray(kp, float), np.asarray(kd, float)
        joints = self.model.n - 1
        if kp.shape != (joints,) or kd.shape != (joints,):
            raise ValueError(f"gains need {joints} kp and {joints} kd values")
        if not (np.all(np.isfinite(kp)) and np.all(np.isfinite(kd)) and np.all(kp > 0) and np.all(kd > 0)):
            raise ValueError("gains must all be finite and > 0")
        self.integrator.substep_count(self.x, self.dt, kd)  # ValueError if the integrator cannot follow them
        self.kp, self.kd = kp.copy(), kd.copy()

    def reset(self) -> None:
        """Back to the initial state; time keeps running (stamps stay monotonic)."""
        self._restart()
        self.waiting_since = self.clock()
        self._report(Event.RESEND)

    def set_paused(self, paused: bool) -> bool:
        """Pause or run; False (and it stays paused) when asked to run on past the stop distance, which
        would change a result already reported: raise stop_distance or reset first."""
        if not paused and self.past_stop_distance():
            return False
        self.paused = bool(paused)
        if self.paused:
            return True
        if self.mode == "realtime":
            self.wall_start = self.clock() - self.k * self.dt  # simulated time resumes where it stopped
            self._report(Event.RESEND)  # whoever joined during the pause (a recorder) gets this state too
            return True
        self.waiting_since = self.clock()
        self._report(Event.RESEND)  # whoever joined during the pause sees the current state
        if self.bus:
            if self.pending is not None and not self.failed:
                (command, stamp_ns), self.pending = self.pending, None
                self._bus_step(command, stamp_ns)
            elif not self.unanswered:
                self._bus_run()
            return True
        if self.held is not None and not self.failed:
            command, self.held = self.held, None
            self.step(self._command_now(command))
        return True

    def past_stop_distance(self) -> bool:
        return self.stop_distance > 0 and self.distance() >= self.stop_distance

    # --- reporting --------------------------------------------------------------------------------
    def diagnose(self) -> Diagnosis:
        """Health and the statistics since the previous call (step rate, real-time factor)."""
        now = self.clock()
        c = self.counters
        rate = (c.steps - self._diagnosed_steps) / max(now - self._last_diagnosis, 1e-9)
        dropped_now = c.dropped_periods - self._diagnosed_dropped
        self._last_diagnosis, self._diagnosed_steps, self._diagnosed_dropped = now, c.steps, c.dropped_periods
        if self.failed:
            level, message = "error", f"stopped: {self.failed}"
        elif self.mode == "lockstep" and not self.paused and now - self.waiting_since > self.stall_error_after:
            level, message = "error", (f"stalled: no joint command for {now - self.waiting_since:.1f} s "
                                       "(is the controller running?)")
        elif self.mode == "lockstep" and not self.paused and now - self.waiting_since > self.command_timeout:
            level, message = "warn", f"waiting for a joint command for {now - self.waiting_since:.1f} s"
        elif self.mode == "realtime" and self.timed_out:
            level, message = "warn", (f"no joint command for {now - self.last_command_wall:.1f} s: "
                                      f"{self.timeout_action.replace('_', ' ')} (command_timeout_action)")
        elif self.mode == "realtime" and not self.paused and (dropped_now or rate * self.dt < 0.9):
            level, message = "warn", "falling behind real time"
        else:
            level = "ok"
            message = "reached stop_distance" if self.reached else "paused" if self.paused else "running"
        integrator = self.integrator
        values = {
            "mode": self.mode, "command_mode": integrator.mode, "integrator": integrator.integrator,
            "sim_time": f"{self.k * self.dt:.6f}", "steps": str(c.steps), "step_rate_hz": f"{rate:.1f}",
            "real_time_factor": f"{rate * self.dt:.3f}", "stale_commands": str(c.stale),
            "command_timeouts": str(c.timeouts), "physics_seconds": f"{self.physics_seconds:.3f}",
            "wall_seconds": f"{now - self.wall_start:.3f}",
            "numerical_health": "diverged" if self.failed else "ok", "reached": str(self.reached).lower(),
        }
        if self._limited:
            robot = self.model.params
            values.update(effort_limit_Nm=f"{robot.effort_limit:g}", velocity_limit_rad_s=f"{robot.velocity_limit:g}",
                          angle_limit_rad=f"{robot.angle_limit:g}", saturated_periods=str(c.saturated),
                          saturation_time_s=f"{c.saturated * self.dt:.3f}", stop_periods=str(c.at_stop),
                          stop_time_s=f"{c.at_stop * self.dt:.3f}")
        if integrator.actuator_lag > 0:
            values.update(actuator_lag_s=f"{integrator.actuator_lag:g}")
        if self.mode == "realtime":
            p50, p99 = self.lateness.percentiles((50, 99))
            values.update(late_ticks=str(c.late_ticks), dropped_periods=str(c.dropped_periods),
                          max_lateness_s=f"{c.max_lateness:.6f}", mean_lateness_s=f"{c.mean_lateness:.6f}",
                          lateness_p50_s=f"{p50:.6f}", lateness_p99_s=f"{p99:.6f}")
        return Diagnosis(level, message, values)


class CommandSource(Protocol):
    """Anything that answers a state with a joint command (snake_control.GaitController does)."""

    def command(self, t: float, phi: Array, phid: Array) -> JointCommand: ...


@dataclass
class SampledRun:
    """A lockstep run without ROS: what the simulator would publish at each stamp t_k = k dt."""

    t: Array  # (K+1,)
    x: Array  # (K+1, 2n+4)
    phi: Array  # (K+1, n-1)
    phid: Array
    effort: Array  # torque in force at t_k (left limit; zero at t_0)
    command_effort: Array  # (K, n-1) u_k sent for each period
    work: Array  # (K,) exact joint work per period
    measured_phi: Array | None = None  # (K+1, n-1) with sensors: what the controller was sent
    measured_phid: Array | None = None


def run_sampled(
    model: SnakeModel, controller: CommandSource, x0: Array, dt: float, duration: float,
    integrator: FixedStepIntegrator, sensors: StateChannel | None = None, command_delay: DelayLine | None = None,
) -> SampledRun:
    """Lockstep without ROS: the controller answers each state t_k, the session advances on that answer;
    with ``sensors`` (and ``command_delay``) the controller answers each state the sensors and the bus
    deliver, in order, as it answers the simulator node's /joint_states (the same draws in the same order
    from the same seed); raises SimulationDiverged."""
    dt_ns = int(round(dt * 1e9))
    if dt_ns <= 0:
        raise ValueError(f"control period must be >= 1 ns, got {dt}")
    steps = int(round(duration / dt))
    joints = model.n - 1
    xs = np.empty((steps + 1, model.layout.size))
    efforts = np.zeros((steps + 1, joints))
    command_effort = np.empty((steps, joints))
    work = np.empty(steps)
    ts = np.array([stamp_seconds(k * dt_ns) for k in range(steps + 1)])
    measured = np.full((2, steps + 1, joints), np.nan) if sensors is not None else None
    if sensors is None and command_delay is None:
        session = SimulationSession(model, integrator, x0, dt_ns)
        xs[0] = session.x
        for k in range(steps):
            command = controller.command(session.t, *session.joints())
            if session.step(command) is Event.FAILED:
                raise SimulationDiverged(session.failed)
            xs[k + 1], efforts[k + 1] = session.x, session.effort
            command_effort[k], work[k] = command.effort, session.last_work
    else:
        def record(event: Event) -> None:
            k = session.k
            if event in (Event.STEPPED, Event.REACHED) and 0 < k <= steps:
                xs[k], efforts[k] = session.x, session.effort
                command_effort[k - 1] = (session.held or session.zero_command).effort
                work[k - 1] = session.last_work

        session = SimulationSession(model, integrator, x0, dt_ns, sensors=sensors, command_delay=command_delay,
                                    listener=record)
        xs[0] = session.x
        while session.k < steps:
            delivered = session.take_outbox()
            for stamp_ns, phi, phid, _effort in delivered:
                k = stamp_ns // dt_ns
                if measured is not None and k <= steps:
                    measured[0, k], measured[1, k] = phi, phid
                session.offer(controller.command(stamp_seconds(stamp_ns), phi, phid), stamp_ns)
                if session.k >= steps:
                    break
            if not delivered:
                session.watchdog()  # nothing to answer: the session runs on
            if session.failed:
                raise SimulationDiverged(session.failed)
        for stamp_ns, phi, phid, _effort in session.take_outbox():  # delivered with the last period
            k = stamp_ns // dt_ns
            if measured is not None and k <= steps:
                measured[0, k], measured[1, k] = phi, phid
    D = model.mats.D
    return SampledRun(t=ts, x=xs, phi=xs[:, model.layout.theta] @ D.T, phid=xs[:, model.layout.theta_dot] @ D.T,
                      effort=efforts, command_effort=command_effort, work=work,
                      measured_phi=None if measured is None else measured[0],
                      measured_phid=None if measured is None else measured[1])
