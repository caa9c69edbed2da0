"""Lockstep without ROS: a controller answers each state the session publishes, as the controller node
answers /joint_states, and the run comes back as arrays (tests, benchmarks, the fidelity table)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from snake_sim.engine.imperfections import DelayLine, StateChannel
from snake_sim.engine.session import Event, SimulationSession
from snake_sim.physics.fixed_step import FixedStepIntegrator, SimulationDiverged
from snake_sim.physics.model import SnakeModel
from snake_sim.physics.servo import JointCommand
from snake_sim.stamps import stamp_seconds

Array = NDArray[np.float64]


class CommandSource(Protocol):
    """Anything that answers a state with a joint command (snake_control.GaitController does)."""

    def command(self, t: float, phi: Array, phid: Array) -> JointCommand:
        """The joint command answering the state (phi, phid) at time t."""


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
    run = _Recording(model, int(round(duration / dt)), dt_ns, measuring=sensors is not None)
    if sensors is None and command_delay is None:
        run.direct(SimulationSession(model, integrator, x0, dt_ns), controller)
    else:
        run.through_bus(SimulationSession.create(model, integrator, x0, dt_ns, sensors=sensors,
                                                 command_delay=command_delay, listener=run.record), controller)
    return run.result()


class _Recording:
    """The arrays of a sampled run, filled as the session steps."""

    def __init__(self, model: SnakeModel, steps: int, dt_ns: int, measuring: bool) -> None:
        joints = model.n - 1
        self.model, self.steps, self.dt_ns = model, steps, dt_ns
        self.xs = np.empty((steps + 1, model.layout.size))
        self.efforts = np.zeros((steps + 1, joints))
        self.command_effort = np.empty((steps, joints))
        self.work = np.empty(steps)
        self.measured = np.full((2, steps + 1, joints), np.nan) if measuring else None
        self.session: SimulationSession | None = None  # the one stepping through the bus

    def direct(self, session: SimulationSession, controller: CommandSource) -> None:
        """Each state answered at once with the true joints."""
        self.xs[0] = session.x
        for k in range(self.steps):
            command = controller.command(session.t, *session.joints())
            if session.step(command) is Event.FAILED:
                raise SimulationDiverged(session.failed)
            self.xs[k + 1], self.efforts[k + 1] = session.x, session.effort
            self.command_effort[k], self.work[k] = command.effort, session.last_work

    def record(self, event: Event) -> None:
        """The session's listener: each period stepped through the bus."""
        session = self.session
        if session is None:
            return
        k = session.k
        if event in (Event.STEPPED, Event.REACHED) and 0 < k <= self.steps:
            self.xs[k], self.efforts[k] = session.x, session.effort
            self.command_effort[k - 1] = (session.held or session.zero_command).effort
            self.work[k - 1] = session.last_work

    def through_bus(self, session: SimulationSession, controller: CommandSource) -> None:
        """Each state the sensors and the bus deliver answered in order; the session runs on between."""
        self.session = session
        self.xs[0] = session.x
        while session.k < self.steps:
            delivered = session.take_outbox()
            for stamp_ns, phi, phid, _effort in delivered:
                self.measure(stamp_ns, phi, phid)
                session.offer(controller.command(stamp_seconds(stamp_ns), phi, phid), stamp_ns)
                if session.k >= self.steps:
                    break
            if not delivered:
                session.watchdog()  # nothing to answer: the session runs on
            if session.failed:
                raise SimulationDiverged(session.failed)
        for stamp_ns, phi, phid, _effort in session.take_outbox():  # delivered with the last period
            self.measure(stamp_ns, phi, phid)

    def measure(self, stamp_ns: int, phi: Array, phid: Array) -> None:
        """What the controller was sent for the state stamped ``stamp_ns``."""
        k = stamp_ns // self.dt_ns
        if self.measured is not None and k <= self.steps:
            self.measured[0, k], self.measured[1, k] = phi, phid

    def result(self) -> SampledRun:
        """The run as arrays at the stamps t_k = k dt."""
        model, xs, measured = self.model, self.xs, self.measured
        D = model.mats.D
        return SampledRun(t=np.array([stamp_seconds(k * self.dt_ns) for k in range(self.steps + 1)]), x=xs,
                          phi=xs[:, model.layout.theta] @ D.T, phid=xs[:, model.layout.theta_dot] @ D.T,
                          effort=self.efforts, command_effort=self.command_effort, work=self.work,
                          measured_phi=None if measured is None else measured[0],
                          measured_phid=None if measured is None else measured[1])
