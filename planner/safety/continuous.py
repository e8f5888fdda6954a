"""Separation of executed motion, in continuous time, and the certificate a plan must pass.

Between two samples the drones fly the zero-order-hold motion p(s) = p + v s + a s^2 / 2. The
distance of two such motions over a step is bounded from below by cutting the step into
`substeps` pieces, taking the exact distance from the origin to each chord of the relative
motion, and subtracting the largest gap between a chord and the arc, |a_rel| h^2 / 8.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

SUBSTEPS = 4
CERTIFICATE_TOLERANCE = 1e-6
"""Slack [m] of the certificate, for floating point only."""

REFINED_SUBSTEPS = 64
"""Substeps of the second look at a step whose bound falls just short of what is required:
its sag, |a_rel| (T / 64)^2 / 8, is below the tolerance for any relative acceleration the
bounds allow (a pair pushing apart from exactly its floor passes instead of failing by the
first look's sag)."""

REFINE_BAND = 0.02
"""How far short [m] a step's first bound may fall for it to get the second look."""


def norms(x: Array) -> Array:
    """Lengths (...) of vectors (..., 3): a fifth of np.linalg.norm's time on the arrays
    here, where the certificate and the cut pairs' planes take tens of thousands of them a
    flight (30,888 calls in the 22 five-iteration rounds of the capped sphere-100)."""
    return np.asarray(np.sqrt(x[..., 0] ** 2 + x[..., 1] ** 2 + x[..., 2] ** 2))


def segment_distance(d0: Array, d1: Array) -> Array:
    """Distance from the origin to the segments d0 -> d1, (..., 3) -> (...)."""
    e = d1 - d0
    ee = np.sum(e * e, axis=-1)
    s = np.clip(-np.sum(d0 * e, axis=-1) / np.maximum(ee, 1e-18), 0.0, 1.0)
    closest = d0 + s[..., None] * e
    return norms(closest)


def clearance(
    dp: Array, dv: Array, da: Array, dt: float, substeps: int = SUBSTEPS
) -> Array:
    """Lower bound of the distance over each step of a relative motion.

    Args:
        dp: Relative positions at the start of each step, (..., N, 3) [m].
        dv: Relative velocities at the start of each step, (..., N, 3) [m/s].
        da: Relative accelerations held over each step, (..., N, 3) [m/s^2].
        dt: Step T in [s].

    Returns:
        (..., N) [m]: a lower bound of min over s in [0, T] of |dp + dv s + da s^2 / 2|.
    """
    h = dt / substeps
    s = np.arange(substeps + 1) * h  # (S + 1,)
    pts = (
        dp[..., None, :]
        + dv[..., None, :] * s[:, None]
        + 0.5 * da[..., None, :] * (s * s)[:, None]
    )  # (..., N, S + 1, 3)
    chords = segment_distance(pts[..., :-1, :], pts[..., 1:, :]).min(axis=-1)
    sag = norms(da) * h * h / 8.0
    return np.asarray(chords - sag)


def clearance_floor(dp: Array, dv: Array, da: Array, dt: float) -> Array:
    """A cheaper, looser lower bound (..., N) [m] than `clearance`, for pruning far pairs:
    |dp| - |dv| T - |da| T^2 / 2 (the triangle inequality over the step). Arguments as in
    `clearance`."""
    return np.asarray(
        norms(dp) - norms(dv) * dt - 0.5 * norms(da) * dt * dt
    )


def plan_clearance(
    p_i: Array, v_i: Array, a_i: Array, p_j: Array, v_j: Array, a_j: Array, dt: float
) -> Array:
    """Per-step distance lower bound (..., N) between planned motions.

    p and v are (..., N + 1, 3) samples, a is (..., N, 3), broadcast against each other; a body
    without dynamics (an obstacle) passes its velocities and accelerations as zeros.
    """
    return clearance(
        p_i[..., :-1, :] - p_j[..., :-1, :], v_i[..., :-1, :] - v_j[..., :-1, :], a_i - a_j, dt
    )



def clearance_margin(dp: Array, dv: Array, da: Array, dt: float, floor: Array) -> Array:
    """clearance(...) - floor, (..., N) [m], with a finer second look at the steps that fall
    just short (within REFINE_BAND), so near-misses are judged on a bound within tolerance."""
    margin = clearance(dp, dv, da, dt) - floor
    close = (margin < -CERTIFICATE_TOLERANCE) & (margin > -REFINE_BAND)
    if close.any():
        dp_b, dv_b, da_b = (np.broadcast_to(x, (*margin.shape, 3)) for x in (dp, dv, da))
        floor_b = np.broadcast_to(floor, margin.shape)
        fine = clearance(dp_b[close], dv_b[close], da_b[close], dt, REFINED_SUBSTEPS)
        margin = margin.copy()
        margin[close] = np.maximum(margin[close], fine - floor_b[close])
    return np.asarray(margin)
