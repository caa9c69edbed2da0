"""The one stepping loop: a ROS-free simulation session that every way of running the robot goes through.

In the spirit of dm_control's ``Environment.step``, the session is a small coordinator that hands the
work to its parts: the :class:`~snake_sim.engine.plant.Plant` steps the physics and keeps the states
late commands are anchored at, the :class:`~snake_sim.engine.realtime.RealtimeClock` says when
periods are due, the :class:`~snake_sim.engine.bus.Bus` carries states and commands through the
sensors' and the bus's imperfections, :class:`~snake_sim.engine.rules.SessionRules` says how it waits
and stops, and :mod:`snake_sim.engine.diagnostics` reports. The session itself owns the command in
force and the protocol around it. :func:`snake_sim.engine.sampled.run_sampled`, the simulator node and
the fidelity benchmark all step through :meth:`SimulationSession.step`; tests drive it directly, with a
fake clock.

Timing modes:

- ``lockstep``: the state stamped t_k is answered by the command stamped t_k, which advances the
  session one period (:meth:`offer`); any other stamp is stale.
- ``realtime``: :meth:`tick` advances as many periods as the clock says are due, under the newest
  command held; a command answers a state already passed, so it is anchored at that state
  (:class:`~snake_sim.physics.servo.CommandAnchor`). Behind schedule (a stalled machine), each tick
  catches up at most ``MAX_CATCH_UP`` periods, so commands and services are served in between; more
  than ``MAX_BEHIND`` seconds behind, the rest are dropped and simulated time slips.

The session tells its owner what happened through a listener called with an :class:`Event`.
"""

from __future__ import annotations

import enum
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from snake_sim.engine.bus import Bus
from snake_sim.engine.diagnostics import Counters, Diagnosis, DiagnosticsReport
from snake_sim.engine.imperfections import DelayLine, StateChannel
from snake_sim.engine.plant import Plant
from snake_sim.engine.realtime import MAX_BEHIND, MAX_CATCH_UP, RealtimeClock
from snake_sim.engine.rules import MODES, TIMEOUT_ACTIONS, SessionRules
from snake_sim.physics.fixed_step import FixedStepIntegrator, SimulationDiverged
from snake_sim.physics.model import SnakeModel
from snake_sim.physics.servo import JointCommand, ServoSetpoint

Array = NDArray[np.float64]
__all__ = ["MAX_BEHIND", "MAX_CATCH_UP", "MODES", "TIMEOUT_ACTIONS", "Counters", "Diagnosis", "Event",
           "SessionRules", "SimulationSession"]
RESEND_AFTER = 0.2  # s: lockstep resends the state a command has not answered (a late controller)


class Event(enum.Enum):
    """What the session reports to its listener."""

    STEPPED = "stepped"  # one period advanced: publish the new state
    RESEND = "resend"  # publish the current state again (someone may have missed it)
    UNANSWERED = "unanswered"  # the state again for a controller that has not answered it (lockstep)
    REACHED = "reached"  # the stop distance was reached: the session paused itself
    FAILED = "failed"  # the integration diverged: the session stopped (``failed`` says why)


class SimulationSession:
    """A robot advanced one control period at a time under joint commands."""

    def __init__(
        self, model: SnakeModel, integrator: FixedStepIntegrator, x0: Array, dt_ns: int,
        rules: SessionRules | None = None, bus: Bus | None = None,
        listener: Callable[[Event], None] | None = None, clock: Callable[[], float] = time.monotonic,
        kp: Array | None = None, kd: Array | None = None,
    ) -> None:
        self.rules = rules or SessionRules()
        self.bus = bus or Bus(None, None, lockstep=self.rules.mode == "lockstep")
        self.plant = Plant(model, integrator, x0, dt_ns, self.rules.history_periods,
                           keeps_history=self.rules.mode == "realtime" or self.bus.waits)
        self.listener = listener or (lambda _event: None)
        self.clock = clock
        self.realtime = RealtimeClock(self.plant.dt, clock)
        self.counters = Counters()
        self.report = DiagnosticsReport(self.realtime.wall_start)
        joints = model.n - 1
        self.set_gains(np.full(joints, 1.0) if kp is None else kp, np.full(joints, 1.0) if kd is None else kd)
        self.zero_command = JointCommand.pure_torque(np.zeros(joints))
        self.paused = self.rules.start_paused  # so that late subscribers (recorders, tests) see t = 0
        self.timed_out = False  # real time: the timeout action is in force
        # waiting_since: when the session last advanced (or was released or reset); resends do not move it.
        self.waiting_since = self._last_resend = self.last_command_wall = self.realtime.wall_start
        self._restart()

    @classmethod
    def create(cls, model: SnakeModel, integrator: FixedStepIntegrator, x0: Array, dt_ns: int,
               sensors: StateChannel | None = None, command_delay: DelayLine | None = None,
               **options: Any) -> SimulationSession:
        """A session whose rules are ``options`` (the fields of :class:`SessionRules`) and whose bus
        carries ``sensors`` and ``command_delay``; ``listener``, ``clock``, ``kp`` and ``kd`` as for
        the constructor."""
        own = {k: options.pop(k) for k in ("listener", "clock", "kp", "kd") if k in options}
        rules = SessionRules(**options)
        return cls(model, integrator, x0, dt_ns, rules, Bus(sensors, command_delay, rules.mode == "lockstep"),
                   **own)

    def _restart(self) -> None:
        self.plant.restart()
        self.failed: str | None = None
        self.reached = False
        # lockstep: answers the current stamp; real time: in force
        self.held: JointCommand | ServoSetpoint | None = None
        self.held_answers: int | None = None  # real time: the stamp of the state ``held`` answers
        self.bus.clear()
        self.bus.measure(self.plant)

    # --- where the session is (the plant's, for the nodes) ---------------------------------------------
    @property
    def model(self) -> SnakeModel:
        """The robot's model."""
        return self.plant.model

    @property
    def integrator(self) -> FixedStepIntegrator:
        """The fixed-step integrator of each period."""
        return self.plant.integrator

    @property
    def mode(self) -> str:
        """``lockstep`` or ``realtime``."""
        return self.rules.mode

    @property
    def dt(self) -> float:
        """The control period, s."""
        return self.plant.dt

    @property
    def dt_ns(self) -> int:
        """The control period, ns."""
        return self.plant.dt_ns

    @property
    def k(self) -> int:
        """Periods advanced since t = 0."""
        return self.plant.k

    @property
    def x(self) -> Array:
        """The current state (eq. 18)."""
        return self.plant.x

    @property
    def effort(self) -> Array:
        """The joint torques in force just before the current stamp, N m."""
        return self.plant.effort

    @property
    def stamp_ns(self) -> int:
        """The current state's stamp, ns."""
        return self.plant.stamp_ns

    @property
    def t(self) -> float:
        """The current state's time, s."""
        return self.plant.t

    @property
    def applied_work(self) -> float:
        """Joint work of every period stepped, J (resets do not undo it)."""
        return self.plant.applied_work

    @property
    def physics_seconds(self) -> float:
        """Wall seconds spent integrating."""
        return self.plant.physics_seconds

    @property
    def last_work(self) -> float:
        """The joint work of the last period advanced, J (0 before the first)."""
        step = self.plant.last_step
        return 0.0 if step is None else step.work

    def joints(self) -> tuple[Array, Array]:
        """(phi, phid) of the current state."""
        return self.plant.joints()

    def power(self) -> float:
        """Joint power at the current stamp, W (eq. 22)."""
        return self.plant.power()

    def distance(self) -> float:
        """How far the CM has moved from the initial state, m."""
        return self.plant.distance()

    def take_outbox(self) -> list[tuple]:
        """The measured states delivered since the last call (for the node to publish), oldest first."""
        return self.bus.take_outbox()

    # --- stepping ---------------------------------------------------------------------------------
    def step(self, command: JointCommand, answers: int | None = None) -> Event:
        """Advance one control period under ``command``; ``answers`` is the stamp of the (older) state it
        was computed from. Returns and reports STEPPED, REACHED or FAILED."""
        try:
            result = self.plant.advance(command, answers)
        except SimulationDiverged as exc:
            self.failed = str(exc)
            return self._report(Event.FAILED)
        c = self.counters
        c.saturated += result.limited
        c.at_stop += result.at_stop
        c.steps += 1
        self.waiting_since = self.clock()
        self.bus.measure(self.plant)
        if self.past_stop_distance():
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
        bus = self.bus
        if bus.waits:
            if stamp_ns != bus.awaiting or not bus.unanswered:
                self.counters.stale += 1  # an answer to a state the bus has delivered a newer one since
                return False
            bus.unanswered = False
            if self.paused or self.failed:
                bus.pending = (command, stamp_ns)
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
        return self.bus.awaiting if self.bus.waits else self.stamp_ns

    def _command_now(self, command: JointCommand | ServoSetpoint) -> JointCommand:
        """The period's command: joint targets become the servo command from the state at its start."""
        return command.at(*self.joints()) if isinstance(command, ServoSetpoint) else command

    def _bus_step(self, command: JointCommand | ServoSetpoint, stamp_ns: int) -> None:
        """Lockstep with a bus: the answer to the newest delivered state goes onto the command bus; the
        periods run on the command in force until the bus delivers another state to answer."""
        self.last_command_wall = self.clock()
        if self.bus.command_delay is not None:
            self.bus.command_delay.push(self.k, (command, stamp_ns))
        else:
            self.held, self.held_answers = command, stamp_ns
        self._bus_run()

    def _bus_run(self) -> None:
        """Lockstep with a bus: step on the command in force until a state is delivered to answer."""
        history = self.plant.history
        while not (self.paused or self.failed):
            if self.bus.command_delay is not None:
                for due, answers in self.bus.command_delay.due(self.k):
                    self.held, self.held_answers = due, answers
            command = self.held or self.zero_command
            # A torque answers its state (anchored there); joint targets act from each period's own state.
            answers = (self.held_answers if self.held_answers in history and not isinstance(command, ServoSetpoint)
                       else None)
            if self.step(self._command_now(command), answers) is not Event.STEPPED:
                return
            if self.bus.unanswered:
                return  # a state is out: wait for its answer

    def _hold(self, command: JointCommand | ServoSetpoint, stamp_ns: int | None) -> bool:
        """Real time: keep ``command`` in force if it is the newest answer (``stamp_ns`` None: a target
        that answers no particular state)."""
        if stamp_ns is None:
            self.held, self.held_answers = command, None
            return True
        if stamp_ns not in self.plant.history:
            self.counters.stale += 1  # answers no state we remember: cannot anchor it
            return False
        if self.held_answers is None or stamp_ns > self.held_answers:
            self.held, self.held_answers = command, stamp_ns
        return True

    def _receive(self, command: JointCommand | ServoSetpoint, stamp_ns: int | None) -> bool:
        """Real time: a command arrives; onto the bus, or held at once."""
        self.last_command_wall, self.timed_out = self.clock(), False
        if self.bus.command_delay is not None:
            self.bus.command_delay.push(self.k, (command, stamp_ns))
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
        if self.bus.command_delay is not None:
            for command, stamp_ns in self.bus.command_delay.due(self.k):
                self._hold(command, stamp_ns)
        rules = self.rules
        if (rules.timeout_action != "hold" and not self.timed_out
                and self.clock() - self.last_command_wall > rules.command_timeout):
            self.timed_out = True
            self.counters.timeouts += 1
            joints = self.model.n - 1
            if rules.timeout_action == "zero_torque":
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
        advanced = 0
        for _ in range(self.realtime.periods_due(self.k, self.counters)):
            self._before_period()
            command = self.held or self.zero_command
            if self.held_answers is not None and self.held_answers not in self.plant.history:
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
        return self.realtime.seconds_until_due(self.k)

    def watchdog(self) -> float | None:
        """Lockstep: seconds waited for a command when over the timeout (counted), else None; resends
        the state a command has not answered every RESEND_AFTER (a controller that started late). With
        a bus and no state delivered to answer (latency at the start, a lost state), it runs on."""
        if self.paused or self.failed:
            return None
        if self.bus.waits and not self.bus.unanswered:
            self._bus_run()
            return None
        now = self.clock()
        waited = now - self.waiting_since
        timed_out = waited > self.rules.command_timeout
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

    def change_rules(self, **changes: Any) -> None:
        """Rules changed while the session runs (stop_distance, command_timeout, stall_error_after);
        ValueError, and nothing changed, for an impossible one."""
        self.rules = replace(self.rules, **changes)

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
            self.realtime.resume(self.k)  # simulated time resumes where it stopped
            self._report(Event.RESEND)  # whoever joined during the pause (a recorder) gets this state too
            return True
        self.waiting_since = self.clock()
        self._report(Event.RESEND)  # whoever joined during the pause sees the current state
        if self.bus.waits:
            self._resume_bus()
        elif self.held is not None and not self.failed:
            command, self.held = self.held, None
            self.step(self._command_now(command))
        return True

    def _resume_bus(self) -> None:
        bus = self.bus
        if bus.pending is not None and not self.failed:
            (command, stamp_ns), bus.pending = bus.pending, None
            self._bus_step(command, stamp_ns)
        elif not bus.unanswered:
            self._bus_run()

    def past_stop_distance(self) -> bool:
        """Whether the CM is at or past the stop distance (never with stop_distance 0)."""
        stop = self.rules.stop_distance
        return stop > 0 and self.distance() >= stop

    def diagnose(self) -> Diagnosis:
        """Health and the statistics since the previous call (step rate, real-time factor)."""
        return self.report.diagnose(self, self.clock())
