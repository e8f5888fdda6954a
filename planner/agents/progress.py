"""Whether a drone gets anywhere: the corridor leg it flies (`Progress.follow`), its counts of
rounds stuck without its full plan and idle short of its target, and the bounded step aside
that breaks a deadlock (`step_aside`, planner/safety/candidates.py `escape_target`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from planner.admm.area_rows import AreaRows, corridor_width
from planner.admm.prediction import PredictionQP, solve_prediction
from planner.config import PlannerConfig
from planner.safety.candidates import commit, escape_target
from planner.safety.commitment import CommittedMotions, Motion

Array = npt.NDArray[np.float64]

JAM_ROUNDS = 2
"""Rounds in a row without its full plan after which a drone at rest steps aside
(planner/safety/candidates.py, `escape_target`)."""

IDLE_ROUNDS = 3
"""Rounds in a row at rest and short of its target, without getting nearer, after which a
drone steps aside even though its plans pass (a deadlock of plans that all pass: a head-on pair
that does not talk, each at its side of the pair's separating plane)."""
IDLE_SPEED = 0.05
"""[m/s] Slower than this, a drone is at rest for `IDLE_ROUNDS`."""
IDLE_PROGRESS = 0.02
"""[m] Getting nearer its target by less than this in a round is no progress."""


class Progress:
    """One drone's corridor leg and its counts of rounds stuck and idle, kept between rounds.

    Attributes:
        leg: (from, to) [m], the corridor's axis; None before the first round.
        width: [m] The corridor's half-width on this leg.
        stuck: Rounds in a row without the full plan.
        idle: Rounds in a row at rest short of the target, getting no nearer.
    """

    def __init__(self) -> None:
        self.leg: tuple[Array, Array] | None = None
        self.width = 0.0
        self.stuck = 0
        self.idle = 0
        self._last_distance = np.inf  # [m] to the target at the last round

    def follow(self, p0: Array, v0: Array, r: Array, config: PlannerConfig) -> None:
        """The corridor's axis: from the last target (the start at first) to the current one
        `r` [m]; from where the drone is (`p0` [m]) when that last target is beyond the
        corridor (a goal changed in flight), and the idle count against the current target
        (`v0` [m/s])."""
        distance = float(np.linalg.norm(p0 - r))
        if self.leg is None or not np.array_equal(self.leg[1], r):
            start = p0.copy()
            if self.leg is not None:
                last = self.leg[1]
                e = r - last
                s = float(np.clip((p0 - last) @ e / max(float(e @ e), 1e-18), 0.0, 1.0))
                if float(np.linalg.norm(p0 - last - s * e)) <= config.corridor:
                    start = last.copy()
            self.leg = (start, r.copy())
            self.width = corridor_width(config.corridor, p0, self.leg) \
                if config.corridor > 0 else 0.0
            self.idle, self._last_distance = 0, np.inf
        resting = float(np.abs(v0).max()) < IDLE_SPEED
        away = distance > max(IDLE_PROGRESS, 0.25 * config.min_separation)
        nearer = self._last_distance - distance >= IDLE_PROGRESS
        self.idle = self.idle + 1 if resting and away and not nearer else 0
        if nearer or not resting:
            self._last_distance = distance

    def jammed(self, short: bool, shared: bool = False) -> bool:
        """Whether to step aside this round (its plan `short` of the full one or not; its
        target `shared`, closer than min_separation to another drone's: resting short of it
        is then the best there is, and the idle step aside only swung the pair round each
        other every few rounds)."""
        return (short and self.stuck >= JAM_ROUNDS) or (self.idle >= IDLE_ROUNDS and not shared)

    def planned(self, fell_short: bool) -> None:
        """Count the round's plan: the tail or a short one (`fell_short`), or the full one."""
        self.stuck = self.stuck + 1 if fell_short else 0


def step_aside(p0: Array, v0: Array, r: Array, committed: CommittedMotions,
               others: Sequence[int], config: PlannerConfig, qp: PredictionQP,
               area: AreaRows | None, margins: Callable[[list[Motion]], Array]) -> Motion | None:
    """The plan of a drone at `p0` [m], `v0` [m/s], stuck short of `r` [m], that steps aside
    (bounded, inside the corridor and the area `area`) from where the committed motions of
    `others` are now, solved with the collision-ignoring prediction `qp`; None when there is
    no way aside, when no such plan passes `margins`, or when it does not move."""
    near = np.stack([committed[j].positions[0] for j in others]) if others else np.zeros((0, 3))
    target = escape_target(p0, v0, r, near, config, config.world)
    if target is None:
        return None
    out = solve_prediction(qp, p0, v0, target, area=area).u
    plan, _, passed = commit(p0, v0, out, config, lambda m: float(margins([m])[0]), margins)
    return plan if passed and float(np.abs(plan.accelerations).max()) > 0 else None


def shared_target(i: int, references: Array, active: npt.NDArray[np.bool_] | None,
                  separation: float) -> bool:
    """Whether drone i's target (row i of `references` (M, 3) [m]) lies closer than
    `separation` [m] to an active other drone's: both cannot be reached."""
    d = np.linalg.norm(np.asarray(references, float) - references[i], axis=-1)
    others = np.arange(len(d)) != i
    if active is not None:
        others &= np.asarray(active, bool)
    return bool((d[others] < separation).any())
