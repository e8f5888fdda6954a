"""The constraints on one drone alone, eta(k)' (w(k) - o(k)) >= delta(k) for k = 1..N: what its
coordination step enforces besides the ADMM coupling with its neighbours.

- Lost vehicles (obstacles), at their predicted positions.
- The committed plans of neighbours that blocked its last full plans (each may fall back to
  its own at any time: planning around it too keeps the pair from falling back in turn).
- Its own side of the separating planes (planner/safety/commitment.py) of the drones it does not
  talk to this round and comes near: half the pair's floor each, plus half the safety margin.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.admm.linearisation import (
    full_effort,
    pair_normals,
    widened_floor,
    widened_schedule,
)
from planner.config import BrakingEnvelope, PlannerConfig
from planner.safety.commitment import Motion, Stack, pairs
from planner.safety.spacing import Capsules, envelope_radius, stop_obstacles

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class LostVehicles:
    """Lost vehicles as the certificate judges them.

    Attributes:
        positions: Predicted positions (q, N + 1, 3) [m].
        d0, eta0, v_rel: Relative position [m], normal, relative velocity [m/s] now, (q, 3).
        relaxed: Which cannot be kept at min_separation even at full effort (q,).
        margin: The drone's separation [m] on top of min_separation (`ReplanRequest.margin`).
        relaxed_base: Which cannot be kept at min_separation without the margin (None: as
            `relaxed`): a widening never lowers a floor (`widened_floor`).
    """

    positions: Array
    d0: Array
    eta0: Array
    v_rel: Array
    relaxed: npt.NDArray[np.bool_]
    margin: float = 0.0
    relaxed_base: npt.NDArray[np.bool_] | None = None

    def motion(self, k: int, dt: float) -> Motion:
        """Vehicle k's predicted motion: straight lines between its positions."""
        o = self.positions[k]
        v = np.vstack([np.diff(o, axis=0) / dt, np.zeros((1, 3))])
        return Motion(o, v, np.zeros((o.shape[0] - 1, 3)))

    def floors(self, length: int, config: PlannerConfig) -> Array:
        """The distance (q, length) [m] required from each vehicle over each of `length`
        steps (only this drone can move away, at half its acceleration bound)."""
        return widened_floor(
            self.d0, self.eta0, self.v_rel, config.min_separation,
            np.full(self.d0.shape[0], self.margin), 0.5 * config.max_acc, config.dt, length,
            self.relaxed, self.relaxed if self.relaxed_base is None else self.relaxed_base,
        )


@dataclass(frozen=True)
class FixedConstraints:
    """eta (Q, N, 3), o (Q, N, 3) [m], delta (Q, N) [m], and the lost vehicles among them."""

    eta: Array
    o: Array
    delta: Array
    lost: LostVehicles | None


def fixed_constraints(
    index: int,
    config: PlannerConfig,
    p0: Array,
    v0: Array,
    p_bar: Array,
    intent: Array,
    lost: Sequence[Array],
    avoid: Sequence[Array],
    own: Motion,
    silent: Sequence[int],
    silent_motions: Stack,
    reach: float,
    envelope: BrakingEnvelope | None = None,
    stops: Sequence[Capsules] = (),
    margin: float = 0.0,
    avoid_margins: Array | None = None,
    silent_margins: Array | None = None,
) -> FixedConstraints:
    """The constraints of drone `index` at state (p0 [m], v0 [m/s]) linearised around p_bar.

    Args:
        lost: Lost vehicles' predicted positions, each (N + 1, 3) [m].
        avoid: Committed positions of neighbours to plan around, each (N + 1, 3) [m].
        own: This drone's committed motion over N + 1 steps.
        silent: The drones not talked to; silent_motions: their committed motions over
            N + 1 steps, stacked in that order.
        reach: Planes further than this [m] from p_bar and the intent are left out.
        envelope: This drone's failsafe model: its envelope is kept on its side of the
            planes, and clear of `stops`, the braking capsules (start, end, radius,
            active_from) of the committed motions it plans around (planner/safety/spacing.py).
        margin: This drone's separation [m] on top of min_separation, from lost vehicles;
            avoid_margins, silent_margins: each pair's, one per body of `avoid` and drone of
            `silent` (`ReplanRequest.pair_margins`; None: zeros).
    """
    cfg = config
    n = cfg.horizon
    delta = cfg.planning_separation
    extra = np.concatenate([
        np.full(len(lost), margin),
        np.zeros(len(avoid)) if avoid_margins is None else np.asarray(avoid_margins, float),
    ])
    bodies = [*lost, *avoid]
    eta_parts, o_parts, delta_parts = [], [], []
    lost_vehicles = None
    if bodies:
        o = np.stack(bodies)
        d_bar = p_bar[None] - o
        d0 = p0[None] - o[:, 0]
        v_rel = v0[None] - (o[:, 1] - o[:, 0]) / cfg.dt
        eta_o = pair_normals(d_bar, d0, cfg.tilt)
        e0 = eta_o[:, 0]
        schedule, relaxed, relaxed_base = widened_schedule(
            d0, e0, v_rel, delta, cfg.min_separation, extra, 0.5 * cfg.max_acc,
            full_effort(d0, cfg.max_acc, movers=1), cfg.dt, n,
        )
        eta_parts.append(eta_o[:, 1:])
        o_parts.append(o[:, 1:])
        delta_parts.append(schedule[:, 1:])
        q = len(lost)
        if q:
            lost_vehicles = LostVehicles(o[:q], d0[:q], e0[:q], v_rel[:q], relaxed[:q], margin,
                                         relaxed_base[:q])
    if silent:
        # All the silent pairs at once, as the certificate sees them (the same floors and
        # planes, over the horizon instead of its length).
        wider = np.zeros(len(silent)) if silent_margins is None else silent_margins
        against = pairs(index, own, silent, silent_motions, cfg.min_separation + wider, cfg.dt)
        normal = against.normal[:, 1 : n + 1]
        mid = against.mid.positions[:, 1 : n + 1]
        need = 0.5 * against.floor[:, 1 : n + 1] + 0.5 * cfg.safety_margin
        if envelope is not None:
            need = need + envelope_radius(p_bar[None], v0[None], [envelope], cfg.dt)[:, 1:]
        slack = np.minimum(np.sum(normal * (p_bar[1:] - mid), axis=-1).min(axis=-1),
                           np.sum(normal * (intent[1:] - mid), axis=-1).min(axis=-1))
        near = slack <= need.max(axis=-1) + reach
        if near.any():
            eta_parts.append(normal[near])
            o_parts.append(mid[near])
            delta_parts.append(need[near])
    if stops:
        eta_s, o_s, delta_s = stop_obstacles(
            p_bar, envelope_radius(p_bar[None], v0[None], [envelope], cfg.dt)[0], list(stops),
            delta)
        eta_parts.append(eta_s)
        o_parts.append(o_s)
        delta_parts.append(delta_s)
    if not eta_parts:
        return FixedConstraints(np.zeros((0, n, 3)), np.zeros((0, n, 3)), np.zeros((0, n)),
                                lost_vehicles)
    return FixedConstraints(np.concatenate(eta_parts), np.concatenate(o_parts),
                            np.concatenate(delta_parts), lost_vehicles)
