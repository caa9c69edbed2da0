"""The session's counters and its health report (the simulator's /diagnostics status). ROS-free."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from snake_sim.engine.session import SimulationSession


@dataclass
class Counters:
    """What happened since the session started, counted."""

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
        """Mean lateness of the real-time ticks, s."""
        return self.lateness_sum / self.lateness_count if self.lateness_count else 0.0


@dataclass(frozen=True)
class Diagnosis:
    """One health report: a level, a line for people and the figures behind it."""

    level: str  # "ok" | "warn" | "error"
    message: str
    values: dict[str, str] = field(default_factory=dict)


class DiagnosticsReport:
    """Health and the statistics since the previous report (step rate, real-time factor)."""

    def __init__(self, now: float) -> None:
        self._last, self._steps, self._dropped = now, 0, 0

    def diagnose(self, session: SimulationSession, now: float) -> Diagnosis:
        """The report on ``session`` at wall time ``now``."""
        c = session.counters
        rate = (c.steps - self._steps) / max(now - self._last, 1e-9)
        dropped_now = c.dropped_periods - self._dropped
        self._last, self._steps, self._dropped = now, c.steps, c.dropped_periods
        level, message = health(session, now, rate, dropped_now)
        return Diagnosis(level, message, figures(session, now, rate))


def health(session: SimulationSession, now: float, rate: float, dropped_now: int) -> tuple[str, str]:
    """(level, message): the worst thing that is true of the session now."""
    s, rules = session, session.rules
    waited = now - s.waiting_since
    lockstep_running = rules.mode == "lockstep" and not s.paused
    if s.failed:
        return "error", f"stopped: {s.failed}"
    if lockstep_running and waited > rules.stall_error_after:
        return "error", f"stalled: no joint command for {waited:.1f} s (is the controller running?)"
    if lockstep_running and waited > rules.command_timeout:
        return "warn", f"waiting for a joint command for {waited:.1f} s"
    if rules.mode == "realtime" and s.timed_out:
        return "warn", (f"no joint command for {now - s.last_command_wall:.1f} s: "
                        f"{rules.timeout_action.replace('_', ' ')} (command_timeout_action)")
    if rules.mode == "realtime" and not s.paused and (dropped_now or rate * s.dt < 0.9):
        return "warn", "falling behind real time"
    return "ok", "reached stop_distance" if s.reached else "paused" if s.paused else "running"


def figures(session: SimulationSession, now: float, rate: float) -> dict[str, str]:
    """The diagnostics' key/values: timing, counters, the joints' limits and real-time lateness."""
    s, c, integrator = session, session.counters, session.integrator
    values = {
        "mode": s.mode, "command_mode": integrator.mode, "integrator": integrator.integrator,
        "sim_time": f"{s.k * s.dt:.6f}", "steps": str(c.steps), "step_rate_hz": f"{rate:.1f}",
        "real_time_factor": f"{rate * s.dt:.3f}", "stale_commands": str(c.stale),
        "command_timeouts": str(c.timeouts), "physics_seconds": f"{s.physics_seconds:.3f}",
        "wall_seconds": f"{now - s.realtime.wall_start:.3f}",
        "numerical_health": "diverged" if s.failed else "ok", "reached": str(s.reached).lower(),
    }
    robot = s.model.params
    if robot.joints_limited:
        values.update(effort_limit_Nm=f"{robot.effort_limit:g}", velocity_limit_rad_s=f"{robot.velocity_limit:g}",
                      angle_limit_rad=f"{robot.angle_limit:g}", saturated_periods=str(c.saturated),
                      saturation_time_s=f"{c.saturated * s.dt:.3f}", stop_periods=str(c.at_stop),
                      stop_time_s=f"{c.at_stop * s.dt:.3f}")
    if integrator.actuator_lag > 0:
        values.update(actuator_lag_s=f"{integrator.actuator_lag:g}")
    if s.mode == "realtime":
        p50, p99 = s.realtime.lateness.percentiles((50, 99))
        values.update(late_ticks=str(c.late_ticks), dropped_periods=str(c.dropped_periods),
                      max_lateness_s=f"{c.max_lateness:.6f}", mean_lateness_s=f"{c.mean_lateness:.6f}",
                      lateness_p50_s=f"{p50:.6f}", lateness_p99_s=f"{p99:.6f}")
    return values
