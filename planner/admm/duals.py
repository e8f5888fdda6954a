"""The ADMM's duals carried from one round to the next (the warm start of the multipliers)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@dataclass
class SavedDuals:
    """An agent's multipliers at the end of a round: lambda_i (N, 3) and, per coupled
    neighbour j, lambda_{i->j} and lambda_{j->i} (N, 3)."""

    round_id: int
    t0: float
    lam: Array
    lam_to: dict[int, Array]
    lam_from: dict[int, Array]
    fell_back: bool = False
    """True when the drone flew its tail instead of this round's plan."""


@dataclass
class DualMemory:
    """Keeps the last round's duals and hands them to the next, shifted in time like the plan.

    Both drones of a pair shift by the same number of steps, so the duals each holds of the
    other stay consistent; a new neighbour starts from zero.
    """

    saved: SavedDuals | None = field(default=None)

    def save(self, round_id: int, t0: float, lam: Array, lam_to: Array, lam_from: Array,
             coupled: Sequence[int]) -> None:
        self.saved = SavedDuals(
            round_id, t0, lam.copy(),
            {j: lam_to[k].copy() for k, j in enumerate(coupled)},
            {j: lam_from[k].copy() for k, j in enumerate(coupled)},
        )

    def fell_back(self, round_id: int) -> None:
        """Round `round_id` flew the tail, not the plan these duals belong to."""
        if self.saved is not None and self.saved.round_id == round_id:
            self.saved.fell_back = True

    def warm(self, round_id: int, t0: float, flown_round: int | None, dt: float, horizon: int,
             lam: Array, lam_to: Array, lam_from: Array, coupled: Sequence[int]) -> None:
        """Fill lam, lam_to, lam_from (in place) from the saved duals, if they belong to the
        plan being flown (`flown_round`, its round id) and can be shifted to t0 [s]."""
        saved = self.saved
        if saved is None or saved.round_id >= round_id or flown_round != saved.round_id:
            return
        shift = int(round((t0 - saved.t0) / dt))
        if not 0 < shift < horizon:
            return
        if saved.fell_back:
            # The fleet did not fly that round's plans: the new round's problem is the old one
            # again, not its continuation, so the duals are reused as they were.
            shift = 0

        def shifted(x: Array) -> Array:
            if shift == 0:
                return x.copy()
            return np.concatenate([x[shift:], np.repeat(x[-1:], shift, axis=0)], axis=0)

        lam[:] = shifted(saved.lam)
        for k, j in enumerate(coupled):
            if j in saved.lam_to:
                lam_to[k] = shifted(saved.lam_to[j])
            if j in saved.lam_from:
                lam_from[k] = shifted(saved.lam_from[j])
