"""The constraints a drone's round is fixed with besides its coupled neighbours' (seed eq. 8,
planner/agents/coupling.py): the lost vehicles, the committed plans of the neighbours that
blocked its full plan lately (`Avoidance`), the separating planes of the drones it does not
talk to, the others' braking capsules (planner/agents/pacing.py) and the static obstacles
(planner/safety/constraints.py, planner/admm/obstacles.py); and the rows of them that every
prediction keeps (planner/admm/area_rows.py).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from planner.admm.area_rows import AreaRows, half_space_rows
from planner.admm.obstacles import obstacle_constraints
from planner.agents.coupling import COUPLING_DISTANCE
from planner.agents.pacing import stops
from planner.config import PlannerConfig
from planner.protocol.plan import Obstacle, pair_margins
from planner.safety.commitment import CommittedMotions
from planner.safety.constraints import FixedConstraints, fixed_constraints

Array = npt.NDArray[np.float64]

NEAREST_LOST = 16
"""Lost-vehicle rows kept per step when there are more lost vehicles: the most binding at the
linearisation (a drone whose companion went silent is hundreds of points where its failsafe
may have taken it, gcs/onboard/silent.py; 448 of them, a row each per step, cost a round
1.7 s against 0.2). Every lost vehicle is still in the certificate."""
AVOID_ROUNDS = 3
"""Rounds for which a neighbour's committed plan, once it blocked our full plan, is planned
around as well as coupled."""


class Avoidance:
    """The drones whose committed plans blocked a drone's full plan, by the last round one
    did, for `AVOID_ROUNDS` rounds."""

    def __init__(self) -> None:
        self._last: dict[int, int] = {}  # drone -> last round its committed plan blocked us

    def update(self, blocking: Sequence[int], round_id: int) -> list[int]:
        """Note that `blocking` blocked the last full plan; the drones to avoid in round
        `round_id`, ascending."""
        for j in blocking:
            self._last[j] = round_id
        self._last = {j: r for j, r in self._last.items() if round_id - r <= AVOID_ROUNDS}
        return sorted(self._last)


def round_constraints(
    index: int, config: PlannerConfig, committed: CommittedMotions, others: Sequence[int],
    neighbours: Sequence[int], avoided: Sequence[int], p0: Array, v0: Array, p_bar: Array,
    intent: Array, obstacles: Sequence[Obstacle], margins: Array | None = None,
) -> tuple[FixedConstraints, AreaRows | None]:
    """The fixed constraints of drone `index` at (p0 [m], v0 [m/s]) linearised around `p_bar`
    and its `intent` (N+1, 3) [m]: `obstacles` (the request's lost vehicles), the committed
    plans of the `avoided` that are `neighbours`, the planes of the `others` that are not,
    the braking capsules and the flight area's static obstacles; and the rows of the planes
    and static obstacles for every prediction (the committed plans planned around and the
    lost vehicles, which move, are left to the coordination step). `margins` (M,) [m]: each
    drone's separation on top of min_separation (`ReplanRequest.margins`; None: zeros)."""
    cfg = config
    n = cfg.horizon
    avoided = [j for j in avoided if j in committed and j in neighbours]
    avoid = [committed[j].positions[: n + 1] for j in avoided]
    ahead = committed.extended(n + 1)
    talking = set(neighbours)
    silent = [j for j in others if j not in talking]
    braking = (stops(committed, others, p_bar, cfg, COUPLING_DISTANCE)
               if committed.failsafes else [])
    fixed = fixed_constraints(
        index, cfg, p0, v0, p_bar, intent, [ob.positions[: n + 1] for ob in obstacles], avoid,
        ahead[index], silent, committed.stacked(n + 1, silent), COUPLING_DISTANCE,
        committed.envelope(index), braking, 0.0 if margins is None else float(margins[index]),
        pair_margins(margins, index, avoided), pair_margins(margins, index, silent),
    )
    if cfg.world.obstacles:  # static obstacles, as half-spaces like the others' planes
        eta, o, delta = obstacle_constraints(cfg, cfg.world, p0, v0, p_bar, intent,
                                             COUPLING_DISTANCE)
        if eta.shape[0]:
            fixed = dataclasses.replace(
                fixed, eta=np.concatenate([fixed.eta, eta]), o=np.concatenate([fixed.o, o]),
                delta=np.concatenate([fixed.delta, delta]))
    if len(obstacles) > NEAREST_LOST:
        fixed = most_binding(fixed, len(obstacles), p_bar, NEAREST_LOST)
    bodies = min(len(obstacles), NEAREST_LOST) + len(avoid)
    rows = half_space_rows(cfg, p0, v0, fixed.eta[bodies:], fixed.o[bodies:],
                           fixed.delta[bodies:])
    return fixed, rows


def most_binding(fixed: FixedConstraints, q: int, p_bar: Array, k: int) -> FixedConstraints:
    """`fixed` with the rows of its first `q` bodies (the lost vehicles) cut to the `k` of
    least slack at `p_bar` (N + 1, 3) [m] at each step. Each step's rows stand alone (the
    coordination step's problem is one per step), so a row may come from a different body
    at each step."""
    eta, o, delta = fixed.eta[:q], fixed.o[:q], fixed.delta[:q]
    slack = np.einsum("qnd,qnd->qn", eta, p_bar[None, 1:] - o) - delta
    pick = np.argpartition(slack, k - 1, axis=0)[:k]
    return dataclasses.replace(
        fixed,
        eta=np.concatenate([np.take_along_axis(eta, pick[..., None], 0), fixed.eta[q:]]),
        o=np.concatenate([np.take_along_axis(o, pick[..., None], 0), fixed.o[q:]]),
        delta=np.concatenate([np.take_along_axis(delta, pick, 0), fixed.delta[q:]]),
    )
