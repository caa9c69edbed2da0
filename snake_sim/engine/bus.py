"""The sensors and the bus between the controller and the joints, as a session sees them: what each
state becomes on its way out (:class:`~snake_sim.engine.imperfections.StateChannel`), the commands on
their way in (:class:`~snake_sim.engine.imperfections.DelayLine`), and, in lockstep, which delivered
state still waits for its answer. ROS-free."""

from __future__ import annotations

from snake_sim.engine.imperfections import DelayLine, StateChannel
from snake_sim.engine.plant import Plant


class Bus:
    """In lockstep with latency or loss (``waits``) the session waits for the answer to the newest state
    delivered, and a period in which none is delivered runs on the command in force: the same seed,
    the same run. Without sensors the true state goes out at once."""

    def __init__(self, sensors: StateChannel | None, command_delay: DelayLine | None, lockstep: bool) -> None:
        self.sensors, self.command_delay = sensors, command_delay
        states_delayed = sensors is not None and sensors.imp.states_delayed
        self.waits = lockstep and (command_delay is not None or states_delayed)
        self.outbox: list[tuple] = []  # measured states to publish: (stamp ns, phi, phid, effort)
        self.awaiting = 0  # the stamp of the newest state delivered
        self.unanswered = False  # whether that state still waits for its answer
        self.pending: tuple | None = None  # an answer that came while paused

    def clear(self) -> None:
        """A reset: what is on the bus answers states that no longer exist."""
        if self.command_delay is not None:
            self.command_delay.clear()
        if self.sensors is not None:
            self.sensors.line.clear()
            self.outbox = []
            self.pending = None

    def measure(self, plant: Plant) -> None:
        """The plant's current state through the sensors and the bus, into the outbox."""
        if self.sensors is None:
            return
        delivered = self.sensors.send(plant.k, plant.stamp_ns, *plant.joints(), plant.effort)
        self.outbox.extend(delivered)
        if delivered:
            self.awaiting, self.unanswered = delivered[-1][0], True

    def take_outbox(self) -> list[tuple]:
        """The measured states delivered since the last call, oldest first."""
        out, self.outbox = self.outbox, []
        return out
