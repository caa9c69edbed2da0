"""What real joint modules and their bus do to states and commands: encoder quantization, noise,
latency with jitter, lost messages. Off by default, each a simulator parameter, all drawn from one
seeded generator, so a rehearsal repeats exactly (config/hil_rehearsal.yaml, docs/hil.md).

ROS-free. The session measures every period's true state through :class:`StateChannel` and the
simulator publishes what it delivers (the truth stays in /snake/applied_work and /snake/odom); commands
reach the joints through a :class:`DelayLine`. In lockstep the session then waits for the answer to the
newest state delivered and runs periods in which none is delivered on the command in force
(:class:`snake_sim.engine.session.SimulationSession`), so the same seed gives the same run.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass
from typing import Any

import numpy as np

from snake_sim.node_params import check_ranges, param

Array = np.ndarray
MAX_DELAY_PERIODS = 1000  # a second at 1 kHz: more is no bus, and the simulator remembers that much


@dataclass(frozen=True)
class Imperfections:
    """The seeded imperfections of the joint modules and their bus (all off by default). Declared once:
    the simulator's parameters reuse these declarations."""

    encoder_resolution: float = param(0.0, "imperfection: joint angle per encoder count; 0: exact", "rad", low=0)
    angle_noise: float = param(0.0, "imperfection: Gaussian noise on the published joint angles (std)", "rad", low=0)
    rate_noise: float = param(0.0, "imperfection: Gaussian noise on the published joint rates (std)", "rad/s",
                              low=0)
    state_latency: int = param(0, "imperfection: periods between a state and its publication", "periods",
                               low=0, high=MAX_DELAY_PERIODS)
    state_jitter: int = param(0, "imperfection: up to this many periods more, uniformly", "periods",
                              low=0, high=MAX_DELAY_PERIODS)
    state_loss: float = param(0.0, "imperfection: probability that a state is never published", low=0,
                              high=0.99)
    command_latency: int = param(0, "imperfection: periods between a command's arrival and its effect",
                                 "periods", low=0, high=MAX_DELAY_PERIODS)
    command_jitter: int = param(0, "imperfection: up to this many periods more, uniformly", "periods",
                                low=0, high=MAX_DELAY_PERIODS)
    command_loss: float = param(0.0, "imperfection: probability that a command is dropped", low=0,
                                high=0.99)
    seed: int = param(0, "seed of the imperfections' random draws (the same seed, the same run)")

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def measuring(self) -> bool:
        """Whether the sensors change the angles or rates (quantization, noise)."""
        return bool(self.encoder_resolution or self.angle_noise or self.rate_noise)

    @property
    def states_delayed(self) -> bool:
        """Whether states can arrive late or not at all."""
        return bool(self.state_latency or self.state_jitter or self.state_loss)

    @property
    def commands_delayed(self) -> bool:
        """Whether commands are late or lost."""
        return bool(self.command_latency or self.command_jitter or self.command_loss)

    @property
    def active(self) -> bool:
        """Whether any imperfection is on."""
        return self.measuring or self.states_delayed or self.commands_delayed

    def generators(self) -> tuple[np.random.Generator, np.random.Generator]:
        """Independent streams for the states and the commands, from the one seed: how many commands
        arrive (a matter of timing in real time) never changes the states' noise."""
        states, commands = np.random.SeedSequence(self.seed).spawn(2)
        return np.random.default_rng(states), np.random.default_rng(commands)



class DelayLine:
    """Items that come due ``latency`` (+ up to ``jitter``) periods after they were pushed, in order of
    their due period (then of arrival), or are lost with probability ``loss``."""

    def __init__(self, latency: int, jitter: int, loss: float, rng: np.random.Generator) -> None:
        self.latency, self.jitter, self.loss, self.rng = int(latency), int(jitter), float(loss), rng
        self._queue: list[tuple[int, int, Any]] = []
        self._order = itertools.count()
        self.lost = 0

    def push(self, k: int, item: Any) -> None:
        """An item sent in period k: lost, or due after the latency and jitter."""
        if self.loss and self.rng.random() < self.loss:
            self.lost += 1
            return
        delay = self.latency + (int(self.rng.integers(0, self.jitter + 1)) if self.jitter else 0)
        heapq.heappush(self._queue, (k + delay, next(self._order), item))

    def due(self, k: int) -> list[Any]:
        """The items due at period ``k`` or before, oldest first."""
        out = []
        while self._queue and self._queue[0][0] <= k:
            out.append(heapq.heappop(self._queue)[2])
        return out

    def clear(self) -> None:
        """Drop everything on the line."""
        self._queue.clear()


class StateChannel:
    """The joint states as the robot's sensors and bus deliver them: ``send`` takes the true state of
    period k and returns the measured states to publish now, as (stamp ns, phi, phid, effort)."""

    def __init__(self, imperfections: Imperfections, rng: np.random.Generator) -> None:
        self.imp = imperfections
        self.rng = rng
        self.line = DelayLine(imperfections.state_latency, imperfections.state_jitter, imperfections.state_loss, rng)

    def measure(self, phi: Array, phid: Array) -> tuple[Array, Array]:
        """Noise on angle and rate, then the encoder's counts."""
        imp = self.imp
        phi = np.array(phi, float)
        phid = np.array(phid, float)
        if imp.angle_noise:
            phi = phi + self.rng.normal(0.0, imp.angle_noise, phi.shape)
        if imp.rate_noise:
            phid = phid + self.rng.normal(0.0, imp.rate_noise, phid.shape)
        if imp.encoder_resolution:
            phi = np.round(phi / imp.encoder_resolution) * imp.encoder_resolution
        return phi, phid

    def send(self, k: int, stamp_ns: int, phi: Array, phid: Array, effort: Array) -> list[tuple]:
        """The state of period k measured and put on the line; what the line delivers now."""
        phi_m, phid_m = self.measure(phi, phid)
        self.line.push(k, (stamp_ns, phi_m, phid_m, np.array(effort, float)))
        return self.line.due(k)
