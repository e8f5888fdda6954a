"""Messages the ADMM agents exchange (the zenoh wire format encodes exactly these).

Positions in [m] in the fleet frame, arrays of documented shape; N is the horizon.
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Hello:
    """Start of a round: the sender's measured state and its linearisation trajectory.

    Attributes:
        position: Measured position [m], (3,); velocity: measured velocity [m/s], (3,).
        p_bar: Linearisation positions p_bar(0..N), (N + 1, 3) [m].
        intent: The collision-ignoring optimal positions (N + 1, 3) [m].
    """

    sender: int
    round_id: int
    position: Array
    velocity: Array
    p_bar: Array
    intent: Array


@dataclass(frozen=True)
class Trajectory:
    """After the prediction step: the sender's predicted positions p(1..N), (N, 3) [m].

    Attributes:
        converged: For each of the last `diameter` iterations, the drones the sender knows
            to have converged there, as (iteration, bit mask) pairs (planner/admm/stopping.py), so
            every agent of a component reaches the same stopping decision at the same
            iteration.
    """

    sender: int
    round_id: int
    iteration: int
    positions: Array
    converged: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class Copies:
    """After the mediation step: the sender's copies w_{sender->r} of its receivers'
    trajectories and its duals lambda_{sender->r}, one row per receiver (one message per
    sender and iteration, not one per pair: a 100-drone round has ~150,000 pairs' worth).

    Attributes:
        receivers: The drones the rows are for, ascending and unique, (k,).
        w: The copies, (k, N, 3) [m]; lam: the duals, (k, N, 3).
    """

    sender: int
    round_id: int
    iteration: int
    receivers: tuple[int, ...]
    w: Array
    lam: Array

    def row(self, receiver: int) -> int | None:
        """The row of `receiver`, None when the bundle has none for it."""
        try:
            return self.receivers.index(receiver)
        except ValueError:
            return None

    def only(self, receivers: Collection[int]) -> Copies:
        """The rows of those of `receivers` the bundle has (what a lossy link lets through)."""
        keep = set(receivers)
        rows = [k for k, r in enumerate(self.receivers) if r in keep]
        return Copies(self.sender, self.round_id, self.iteration,
                      tuple(self.receivers[k] for k in rows), self.w[rows], self.lam[rows])


@dataclass(frozen=True)
class Final:
    """The sender's full plan of the round: positions (N + 1, 3) [m], velocities (N + 1, 3)
    [m/s], accelerations (N, 3) [m/s^2]. (Its only other candidate, the committed plan's tail,
    every drone knows from the request.)"""

    sender: int
    round_id: int
    positions: Array
    velocities: Array
    accelerations: Array

    @property
    def full(self) -> tuple[Array, Array, Array]:
        return (self.positions, self.velocities, self.accelerations)


Message = Hello | Trajectory | Copies | Final


def message_key(msg: Message) -> tuple[str, int, int]:
    """(kind, round_id, step) that identifies which exchange a message belongs to."""
    if isinstance(msg, Hello):
        return ("hello", msg.round_id, 0)
    if isinstance(msg, Trajectory):
        return ("trajectory", msg.round_id, msg.iteration)
    if isinstance(msg, Copies):
        return ("copies", msg.round_id, msg.iteration)
    return ("final", msg.round_id, 0)
