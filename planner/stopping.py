"""The consistent stopping rule of a component's ADMM (every agent stops at one iteration).

Each agent forwards the residuals it learns, hop by hop, with the Trajectory messages; after
iteration t an agent stops when every residual of its component's iteration t - diameter is
below the tolerance (exactly what has reached everyone by then), or at the iteration cap. A
lost message delays what it carried; the runner then spreads the stop one hop per iteration.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Entry = tuple[int, int, float, int]
"""(agent, iteration, residual [m], hops travelled)."""


class StoppingRule:
    """One agent's view of its component's residuals in one round."""

    def __init__(self, index: int, component: Sequence[int], diameter: int) -> None:
        self.index = index
        self.component = list(component)
        self.diameter = diameter
        self._hist: dict[tuple[int, int], float] = {}  # (agent, iteration) -> residual
        self._fresh: list[Entry] = []

    def record(self, iteration: int, residual: float) -> None:
        """This agent's own residual [m] of `iteration`."""
        self._hist[self.index, iteration] = residual
        self._fresh.append((self.index, iteration, residual, 0))

    def learn(self, table: Sequence[Entry]) -> None:
        """Residuals a neighbour forwarded; the new ones travel on until `diameter` hops."""
        # One flat dict: the tables of a capped 100-drone fleet bring each agent ~40 entries
        # from each neighbour every iteration, nearly all already known.
        hist, fresh, last = self._hist, self._fresh, self.diameter - 1
        for agent, s, value, hops in table:
            if (agent, s) not in hist:
                hist[agent, s] = value
                if hops < last:
                    fresh.append((agent, s, value, hops + 1))

    def table(self) -> tuple[Entry, ...]:
        """The entries to forward: our newest, and what we learned that has not yet
        travelled `diameter` hops."""
        out = tuple(self._fresh)
        self._fresh = []
        return out

    def stop_after(self, iteration: int, max_iterations: int, tolerance: float) -> bool:
        if iteration + 1 >= max_iterations:
            return True
        s = iteration - self.diameter
        return s >= 0 and all(
            self._hist.get((agent, s), math.inf) < tolerance for agent in self.component
        )
