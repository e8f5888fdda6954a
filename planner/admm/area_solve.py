"""The prediction QP with the flight area's rows (planner/admm/area_rows.py): checking a
prediction against them, one drone at a time or all in one batched product, and solving the QP
with them exactly (quadprog, Goldfarb-Idnani), adding violated rows until none is."""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from flightmath.log_throttle import Throttle
from planner.admm.area_rows import AREA, CORRIDOR, FEASIBILITY, HALF_SPACES, AreaRows

logger = logging.getLogger(__name__)
_throttle = Throttle(logger)

Array = npt.NDArray[np.float64]

NEAR = 0.05
"""[m] Rows within this of their bound at the box's solution enter the first exact solve."""
MAX_ROUNDS = 6
"""Rounds of adding violated rows to the exact solve."""


def violations(rows: AreaRows, positions: Array, velocities: Array) -> bool:
    """Whether a prediction (p, v (N + 1, 3)) breaks any of the area's rows, or a corridor or
    half-space row by more than its SOFT."""
    return bool((rows.excess(positions, velocities) > rows._stacked[0]).any())


_PARTS: dict[tuple[int, float], tuple[Array, Array, Array, Array]] = {}


def _quadprog_parts(H_inv_factor: Array, max_acc: float) -> tuple[Array, Array, Array]:
    """quadprog's factorised Hessian of the three axes and the box as C'x >= b, once per
    Hessian (a handful per process: one per count of copies)."""
    key = (id(H_inv_factor), max_acc)
    hit = _PARTS.get(key)
    if hit is not None and hit[0] is H_inv_factor:
        return hit[1], hit[2], hit[3]
    if len(_PARTS) > 64:
        _PARTS.clear()
    n3 = 3 * H_inv_factor.shape[0]
    eye = np.eye(n3)
    parts = (np.asarray(np.kron(np.eye(3), H_inv_factor)), np.hstack([eye, -eye]),
             -max_acc * np.ones(2 * n3))
    _PARTS[key] = (H_inv_factor, *parts)
    return parts


def batch_violations(rows: list[AreaRows], motions: list[tuple[Array, Array]]) -> list[bool]:
    """`violations` of several predictions (p, v (N + 1, 3) each) against their rows, the
    rows with one normal for every step (the area's and the corridor's) of all of them in one
    batched product: a check per agent cost a third of its ADMM iteration in seed_custom."""
    if not rows:
        return []
    if len(rows) == 1:  # one agent (its own process): its rows as they are, kept
        W, bound, limit = rows[0].constant_rows
    else:
        n = motions[0][0].shape[0] - 1
        width = max(r._stacked[2].shape[0] for r in rows)
        W = np.zeros((len(rows), width, 6))
        bound = np.full((len(rows), width, n), np.inf)
        limit = np.zeros((len(rows), width, 1))
        for c, r in enumerate(rows):
            lim, constant, Wc, _, index = r._stacked
            W[c, : Wc.shape[0]] = Wc
            bound[c, : Wc.shape[0]] = r.bound[index]
            limit[c, : Wc.shape[0]] = lim[index]
    X = np.stack([np.concatenate([p[1:], v[1:]], axis=-1) for p, v in motions])  # (C, N, 6)
    broken = np.asarray(((W @ X.transpose(0, 2, 1) - bound) > limit).any(axis=(1, 2)))
    out = []
    for c, r in enumerate(rows):
        lim, constant, _, Wv, _ = r._stacked
        hit = bool(broken[c])
        if not hit and Wv.shape[0]:
            p, v = motions[c]
            x = np.concatenate([p[1:], v[1:]], axis=-1)
            values = np.einsum("fkd,kd->fk", Wv, x)
            hit = bool((values - r.bound[~constant] > lim[~constant]).any())
        out.append(hit)
    return out


def solve_with_rows(
    H_inv_factor: Array, g: Array, max_acc: float, rows: AreaRows, u_box: Array,
) -> Array | None:
    """The prediction QP min 1/2 u'Hu + g'u, |u| <= max_acc, with the area rows, exactly.

    Args:
        H_inv_factor: R^-1 of one axis's Hessian H = R'R (quadprog's factorised form).
        g: The gradient per axis, (N, 3).
        max_acc: The box [m/s^2].
        rows: The drone's rows.
        u_box: The solution with the box alone, (N, 3): its violated and nearly active rows
            start the active set.

    Returns:
        u (N, 3), or None when not even the area's rows can all be met (the caller keeps
        the box's solution, and the certificate judges it).
    """
    n = g.shape[0]
    G_inv, box_C, box_b = _quadprog_parts(H_inv_factor, max_acc)
    a = -g.T.ravel()
    d = rows.d
    finite = np.isfinite(d)
    C_all = rows.rows_u.reshape(*d.shape, 3 * n)  # (F, N, 3N), axis-major columns

    def excess_of(u: Array) -> Array:
        flat = u.T.ravel()
        return np.where(finite, C_all @ flat - d, -np.inf)

    for level in (HALF_SPACES, CORRIDOR, AREA):
        # the rows up to `level`; when they cannot all be met, the half-spaces go first (the
        # coordination step and the certificate still hold the drone to them), then the
        # corridor; the area's rows never
        allowed = finite & (rows.rank <= level)[:, None]
        if not allowed.any():
            return None
        u = _solve_level(G_inv, a, box_C, box_b, C_all, d, allowed, excess_of, u_box, n)
        if u is not None:
            return np.clip(u, -max_acc, max_acc)
        if not (rows.rank < level).any():
            break
    _throttle.log(logging.DEBUG, "area", "prediction: the area's rows cannot all be met")
    return None


def _solve_level(G_inv: Array, a: Array, box_C: Array, box_b: Array, C_all: Array, d: Array,
                 allowed: npt.NDArray[np.bool_], excess_of: Callable[[Array], Array],
                 u_box: Array, n: int) -> Array | None:
    """quadprog with the `allowed` rows, adding the violated ones round by round (None:
    inconsistent)."""
    import quadprog

    chosen = allowed & (excess_of(u_box) > -NEAR)
    u = u_box
    for _ in range(MAX_ROUNDS):
        A = np.hstack([box_C, -C_all[chosen].T])
        b = np.concatenate([box_b, -d[chosen]])
        try:
            x = quadprog.solve_qp(G_inv, a, A, b, 0, True)[0]
        except ValueError:  # "constraints are inconsistent, no solution"
            return None
        u = np.ascontiguousarray(x.reshape(3, n).T)
        over = allowed & ~chosen & (excess_of(u) > FEASIBILITY)
        if not over.any():
            return u
        chosen |= over
    _throttle.log(logging.DEBUG, "area", "prediction: area rows still violated after %d "
                  "rounds", MAX_ROUNDS)
    return u
