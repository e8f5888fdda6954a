"""Which neighbours a drone couples with in a round's ADMM, and their linearised constraints
(seed eq. 8): normals that cannot flip and separation schedules that a pair can keep
(planner/admm/linearisation.py).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.admm.linearisation import (
    full_effort,
    pair_normals,
    reachable_turn,
    widened_schedule,
)
from planner.admm.prediction import PredictionQP, solve_prediction
from planner.config import BrakingEnvelope, PlannerConfig
from planner.protocol.messages import Hello
from planner.protocol.plan import ReplanRequest
from planner.safety.commitment import Motion
from planner.safety.spacing import CAP, SPACING_MARGIN, envelope_extent, envelope_radius

Array = npt.NDArray[np.float64]

COUPLING_DISTANCE = 1.0
"""Pairs whose linearisation trajectories and collision-ignoring intents both stay further
apart than the planning separation plus this [m] are not coupled in the round's ADMM, and
drones this far from another's committed plan or separating plane do not plan against it
(the certificate still checks every pair)."""


@dataclass(frozen=True)
class Coupling:
    """The neighbours coupled in a round's ADMM and the constraints linearised for them.

    Attributes:
        coupled: The coupled neighbours, in the order of the neighbours given (m of them).
        eta: Constraint normals, shape (m, N, 3), steps 1..N, towards this drone.
        delta: Separation schedules [m], shape (m, N).
        p_bar: The neighbours' linearisation trajectories [m], shape (m, N, 3), steps 1..N.
    """

    coupled: tuple[int, ...]
    eta: Array
    delta: Array
    p_bar: Array


def couple(
    i: int,
    cfg: PlannerConfig,
    p0: Array,
    v0: Array,
    p_bar: Array,
    intent: Array,
    hellos: Mapping[int, Hello],
    neighbours: Sequence[int],
    envelopes: Sequence[BrakingEnvelope | None] = (),
    margins: Array | None = None,
) -> Coupling:
    """Drone i's coupling with its `neighbours` from their Hellos.

    Args:
        p0, v0: Drone i's measured state [m], [m/s], shape (3,).
        p_bar: Its linearisation trajectory [m], shape (N + 1, 3).
        intent: Its collision-ignoring optimum [m], shape (N + 1, 3).
        hellos: Every neighbour's Hello (lost ones rebuilt from the request).
        envelopes: Each drone's failsafe model (`ReplanRequest.braking`): each pair's
            separation is raised by both envelopes' widths (planner/safety/spacing.py).
        margins: Each pair's separation [m] on top of min_separation, one per neighbour
            (`ReplanRequest.pair_margins`; None: zeros).
    """
    n = cfg.horizon
    comm = list(neighbours)
    if not comm:
        return Coupling((), np.zeros((0, n, 3)), np.zeros((0, n)), np.zeros((0, n, 3)))
    extra = np.zeros(len(comm)) if margins is None else np.asarray(margins, float)
    delta = cfg.planning_separation + extra
    sign = np.array([1.0 if i < j else -1.0 for j in comm])
    p_bar_nb = np.stack([hellos[j].p_bar for j in comm])
    p0_nb = np.stack([hellos[j].position for j in comm])
    v0_nb = np.stack([hellos[j].velocity for j in comm])
    # Canonical order: lower index first, so both drones of a pair compute one eta.
    d_bar = sign[:, None, None] * (p_bar[None] - p_bar_nb)
    d0 = sign[:, None] * (p0[None] - p0_nb)
    v_rel = v0[None] - v0_nb
    limit = reachable_turn(d0, sign[:, None] * v_rel, delta, 2.0 * cfg.max_acc, cfg.dt, n + 1)
    eta = pair_normals(d_bar, d0, cfg.tilt, limit=limit) * sign[:, None, None]
    d0_own = p0[None] - p0_nb
    eta0 = eta[:, 0]
    # Only pairs whose linearisation trajectories come near each other are coupled in the
    # ADMM; the certificate still checks every pair.
    intent_nb = np.stack([hellos[j].intent for j in comm])
    closest = np.minimum(
        np.linalg.norm(d_bar, axis=-1).min(axis=1),
        np.linalg.norm(intent[None] - intent_nb, axis=-1).min(axis=1),
    )
    keep = np.flatnonzero(closest <= delta + COUPLING_DISTANCE)
    required: float | Array = cfg.planning_separation
    if any(e is not None for e in envelopes) and keep.size:
        required = required + failsafe_spacing(
            i, cfg, p_bar, v0, d_bar[keep], d0[keep], limit[keep], sign[keep], p_bar_nb[keep],
            v0_nb[keep], [comm[k] for k in keep], envelopes)
    schedule, _, _ = widened_schedule(
        d0_own[keep], eta0[keep], v_rel[keep], required, cfg.min_separation, extra[keep],
        cfg.max_acc, full_effort(d0_own[keep], cfg.max_acc), cfg.dt, n,
    )
    return Coupling(
        tuple(comm[k] for k in keep), eta[keep, 1:], schedule[:, 1:], p_bar_nb[keep, 1:].copy()
    )


def failsafe_spacing(
    i: int, cfg: PlannerConfig, p_bar: Array, v0: Array, d_bar: Array, d0: Array,
    limit: Array, sign: Array, p_bar_nb: Array, v0_nb: Array, comm: Sequence[int],
    envelopes: Sequence[BrakingEnvelope | None],
) -> Array:
    """(P, N + 1) [m] what drone i's pairs add to their separation for their failsafes
    (planner/safety/spacing.py): a margin, then the larger of both envelopes' widths and how far
    both reach along the pair's line (capped), from both linearisation trajectories, so that
    both drones of a pair compute it from the same floats (their Hellos)."""
    model = list(envelopes) + [None] * (max(i, *comm) + 1 - len(envelopes))
    P = len(comm)
    mine_p = np.broadcast_to(p_bar, (P, *p_bar.shape))
    mine_v = np.broadcast_to(v0, (P, 3))
    own = [model[i]] * P
    theirs = [model[j] for j in comm]
    width = envelope_radius(mine_p[:1], mine_v[:1], own[:1], cfg.dt) \
        + envelope_radius(p_bar_nb, v0_nb, theirs, cfg.dt)
    # Along the pairs' lines (untilted: the tilt only slides head-on pairs round).
    line = pair_normals(d_bar, d0, 0.0, limit=limit) * sign[:, None, None]
    reach = envelope_extent(mine_p, mine_v, own, -line, cfg.dt) \
        + envelope_extent(p_bar_nb, v0_nb, theirs, line, cfg.dt)
    return np.asarray(SPACING_MARGIN + np.maximum(width, np.minimum(reach, CAP)))


def rebuilt_hello(
    request: ReplanRequest, j: int, qp: PredictionQP, committed: Motion, t0: float
) -> Hello:
    """Neighbour j's Hello from what the request says of it, when its own is lost: its
    measured state, its committed plan as the linearisation trajectory (or, without a plan
    still running at `t0` [s], its collision-ignoring optimum from the collision-free QP
    `qp`) and that optimum as its intent."""
    p0 = np.asarray(request.positions[j], float)
    v0 = np.asarray(request.velocities[j], float)
    intent = solve_prediction(qp, p0, v0, np.asarray(request.references[j], float))
    plan = request.flown[j] if request.flown is not None else None
    if plan is not None and plan.t_end > t0 + 1e-9:
        p_bar = committed.positions.copy()
    else:
        p_bar = intent.positions.copy()
    p_bar[0] = p0
    return Hello(j, request.round_id, p0, v0, p_bar, intent.positions)
