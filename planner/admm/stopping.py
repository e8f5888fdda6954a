"""The consistent stopping rule of a component's ADMM (every agent stops at one iteration).

An agent stops after iteration t when every agent of its component had its residual below
the tolerance at iteration t - diameter, or at the iteration cap. What it knows of that
travels hop by hop with the Trajectory messages: for each of the last `diameter` iterations,
the set of agents known to have converged there, as a bit mask (bit j for drone j). Each
agent ORs in its neighbours' masks and sends its own on, so a mask reaches the whole component
within `diameter` iterations, and without lost messages all agents know the same sets when
they decide. A lost message delays what it carried (the next message carries it again while
the iteration is in the window); the runner then spreads the stop one hop per iteration.

(Only "below the tolerance" matters to the decision, so masks carry it: a few integers per
message, where the residuals themselves were ~40 entries from each of 24 neighbours per
iteration in a capped 100-drone fleet, nearly all already known.)
"""

from __future__ import annotations

from collections.abc import Sequence

Converged = tuple[tuple[int, int], ...]
"""(iteration, mask) pairs: bit j of mask set when drone j's residual at that iteration was
below the tolerance."""


class StoppingRule:
    """One agent's view of its component's convergence in one round."""

    def __init__(
        self, index: int, component: Sequence[int], diameter: int, tolerance: float
    ) -> None:
        self.index = index
        self.diameter = diameter
        self.tolerance = tolerance
        self._everyone = sum(1 << j for j in set(component))
        self._below: dict[int, int] = {}  # iteration -> mask

    def record(self, iteration: int, residual: float) -> None:
        """This agent's own residual [m] of `iteration`."""
        if residual < self.tolerance:
            self._below[iteration] = self._below.get(iteration, 0) | 1 << self.index

    def learn(self, converged: Converged) -> None:
        """Masks a neighbour sent."""
        below = self._below
        for s, mask in converged:
            below[s] = below.get(s, 0) | mask

    def table(self, iteration: int) -> Converged:
        """The masks to send with `iteration`'s Trajectory: those of the `diameter` iterations
        before it (older ones have reached everyone they can in time)."""
        below = self._below
        return tuple(
            (s, below[s]) for s in range(max(0, iteration - self.diameter), iteration)
            if below.get(s)
        )

    def stop_after(self, iteration: int, max_iterations: int) -> bool:
        if iteration + 1 >= max_iterations:
            return True
        s = iteration - self.diameter
        everyone = self._everyone
        return s >= 0 and self._below.get(s, 0) & everyone == everyone
