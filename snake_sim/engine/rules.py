"""What a session does besides stepping: its timing mode, when it stops, how long it waits for commands
and what the joints do when they stop. Declared once with :func:`snake_sim.node_params.param`; the
simulator's parameters (:class:`snake_sim.engine.simulator_config.SimulatorConfig`) reuse these
declarations, so a rule is written in one place. ROS-free."""

from __future__ import annotations

from dataclasses import dataclass

from snake_sim.node_params import check_ranges, param

MODES = ("lockstep", "realtime")
TIMEOUT_ACTIONS = ("hold", "hold_position", "zero_torque")  # real time, after command_timeout without a command
HISTORY_PERIODS = 2000  # states kept to anchor late real-time commands (2 s at 1 ms)


@dataclass(frozen=True)
class SessionRules:
    """The session's rules; :meth:`check` raises ValueError naming the first impossible one."""

    mode: str = param("lockstep", "lockstep: step when the command arrives; realtime: step on the wall clock",
                      choices=MODES)
    stop_distance: float = param(0.0, "stop (pause) when the CM is this far from its start; 0: never", "m", low=0,
                                 runtime=True)
    start_paused: bool = param(False, "hold t = 0 until ~/pause false")
    command_timeout: float = param(1.0, "wall time without a command before a warning (lockstep) or "
                                   "command_timeout_action (realtime)", "s", low=0, low_open=True, runtime=True)
    stall_error_after: float = param(10.0, "lockstep: wall time without a command before an ERROR (stalled)", "s",
                                     low=0, low_open=True, runtime=True)
    timeout_action: str = param("hold", "realtime, after command_timeout without a command: hold (the last "
                                "command stays), hold_position (the servos keep the angles), zero_torque",
                                choices=TIMEOUT_ACTIONS)
    history_periods: int = param(HISTORY_PERIODS, "real time: states kept to anchor late commands", "periods",
                                 low=1)

    def __post_init__(self) -> None:
        self.check()

    def check(self) -> None:
        """Each field against its declaration, then the one rule that ties two of them together."""
        check_ranges(self)
        if self.command_timeout > self.stall_error_after:
            raise ValueError(f"need command_timeout <= stall_error_after, got {self.command_timeout}, "
                             f"{self.stall_error_after}")
