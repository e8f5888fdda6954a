"""Linearised collision constraints (seed eq. 8): eta_ij(k)' (w_i(k) - w_j(k)) >= delta_ij(k).

The seed takes eta_ij(k) as the unit vector between the linearisation points, independently at
each step. That has three failure modes this module fixes:

- Coincident points (0/0): eta falls back to the previous step's, then to the current relative
  position, then to a fixed direction.
- Points that cross (two initial trajectories flying through each other): eta flips sign between
  samples and the constraint lets the drones pass through each other. Here eta starts from the
  *measured* relative position and turns by at most `MAX_TURN` per step, so it never flips.
- Normals that ask the impossible: where the linearisation paths of a pair cross, the walked
  normal turns through 180 degrees within the horizon, asking the pair to swap sides faster
  than its acceleration allows, and the round's QP has no solution. Each normal is kept
  within the turn the pair can reach by its step (`reachable_turn`).
- Head-on deadlock: a normal along the line of centres keeps the order of two drones that must
  swap. Each normal is tilted by `tilt` towards a fixed side ("keep right" about the up axis),
  so pressing against the constraint slides the pair around each other.

The required separation also respects what the dynamics allow: two drones that start closer
than delta (or approach too fast to stop, even both braking at full effort) get
delta_ij(k) = min(delta, s(kT)), where s(t) is the distance they reach by pushing apart at a
fraction of their acceleration bound. Every other pair must keep delta, always.

Everything is computed in the canonical order of a pair (lower index first); the other drone of
the pair uses -eta, so both sides of a pair always agree exactly.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

MAX_TURN = 0.3
"""Largest turn of a constraint normal between two steps in [rad] when the linearisation points
jump (cross or coincide)."""

_EPS = 1e-9


def _unit(v: Array) -> tuple[Array, Array]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, _EPS), n[..., 0]


def side_directions(eta: Array) -> Array:
    """A unit vector perpendicular to each eta (..., 3): "to the right" about the up axis.

    For near-vertical normals the north axis is used instead of up.
    """
    up = np.zeros_like(eta)
    up[..., 2] = 1.0
    north = np.zeros_like(eta)
    north[..., 0] = 1.0
    vertical = np.abs(eta[..., 2:3]) > 0.9
    axis = np.where(vertical, north, up)
    side, _ = _unit(np.cross(axis, eta))
    return side


def _turn_towards(current: Array, target: Array, max_angle: float) -> Array:
    """Turn unit vectors `current` (P, 3) towards `target` (P, 3) by at most max_angle [rad]."""
    cos = np.clip(np.sum(current * target, axis=-1), -1.0, 1.0)
    angle = np.arccos(cos)
    # Direction of turning within the plane of current and target; for (anti)parallel
    # pairs, the fixed side direction so that both drones of a pair turn the same way.
    ortho = target - cos[:, None] * current
    ortho_unit, ortho_norm = _unit(ortho)
    degenerate = ortho_norm < 1e-6
    if degenerate.any():
        ortho_unit[degenerate] = side_directions(current[degenerate])
    step = np.minimum(angle, max_angle)[:, None]
    out = np.cos(step) * current + np.sin(step) * ortho_unit
    return _unit(out)[0]


def reachable_turn(d0: Array, v_rel: Array, delta: float | Array, a_rel: float, dt: float,
                   n_steps: int) -> Array:
    """Largest angle [rad] (P, n_steps) between a pair's first normal and its normal at step k
    that the pair can satisfy by then: eta_k' r >= delta is reachable from r0 = d0 only if
    eta_k' r0 >= delta - s(kT), s(t) = |v_rel| t + a_rel t^2 / 2 the most the relative
    position can move [m]. Normals that turn further ask the impossible (a crossing of the
    linearisation paths asks a pair to swap sides within a second), and the round's QP has
    no solution. (`delta` for every pair, or per pair (P,).)"""
    dist = np.linalg.norm(d0, axis=-1)[:, None]
    t = np.arange(n_steps)[None] * dt
    s = np.linalg.norm(v_rel, axis=-1)[:, None] * t + 0.5 * a_rel * t * t
    d = _column(delta)
    return np.asarray(np.arccos(np.clip((d - s) / np.maximum(dist, _EPS), -1.0, 1.0)))


def _limit_turn(eta: Array, limit: Array) -> Array:
    """eta (P, K, 3) turned back towards eta[:, 0] where it is further than `limit` (P, K)."""
    first = eta[:, :1]
    cos = np.clip(np.sum(eta * first, axis=-1), -1.0, 1.0)
    over = np.arccos(cos) > limit
    if not over.any():
        return eta
    ortho, norm = _unit(eta - cos[..., None] * first)
    degenerate = norm < 1e-6
    if degenerate.any():
        ortho[degenerate] = side_directions(np.broadcast_to(first, eta.shape)[degenerate])
    turned = np.cos(limit)[..., None] * first + np.sin(limit)[..., None] * ortho
    return np.where(over[..., None], turned, eta)


def pair_normals(
    d_bar: Array, d0: Array, tilt: float, fallback: Array | None = None,
    limit: Array | None = None,
) -> Array:
    """Constraint normals of pairs in canonical order.

    Args:
        d_bar: Relative linearisation points p_bar_lo(k) - p_bar_hi(k), (P, N + 1, 3) [m],
            row 0 is ignored in favour of d0.
        d0: Measured relative positions p_lo - p_hi now, (P, 3) [m].
        tilt: Sideways tilt of each normal in [rad].
        fallback: Direction used where d0 is zero too, (P, 3); defaults to north.
        limit: Largest turn [rad] from eta[:, 0] at each step, (P, N + 1) (`reachable_turn`).

    Returns:
        eta, (P, N + 1, 3), unit vectors; eta[:, 0] belongs to the current state.
    """
    n_pairs, n_steps, _ = d_bar.shape
    eta = np.empty_like(d_bar)
    if fallback is None:
        fallback = np.tile([1.0, 0.0, 0.0], (n_pairs, 1))
    first, first_norm = _unit(d0)
    small = first_norm < 1e-6
    first[small] = _unit(fallback[small])[0]
    eta[:, 0] = first
    target, target_norm = _unit(d_bar)
    target[:, 0] = first
    # Fast path: where the targets turn smoothly they are the normals; the sequential
    # turn-limited walk starts only at a pair's first jump (or coincident point).
    cos = np.sum(target[:, 1:] * target[:, :-1], axis=-1)
    jump = (cos < np.cos(MAX_TURN)) | (target_norm[:, 1:] < 1e-6)
    eta[:] = target
    walking = np.flatnonzero(jump.any(axis=1))
    if walking.size:
        # Step by step for all walking pairs at once; each walks from its first jump on.
        start = np.argmax(jump[walking], axis=1) + 1
        for k in range(int(start.min()), n_steps):
            rows = walking[start <= k]
            prev = eta[rows, k - 1]
            tgt = np.where((target_norm[rows, k] >= 1e-6)[:, None], target[rows, k], prev)
            eta[rows, k] = _turn_towards(prev, tgt, MAX_TURN)
    if limit is not None:
        eta = _limit_turn(eta, limit)
    if tilt != 0.0:
        eta = np.cos(tilt) * eta + np.sin(tilt) * side_directions(eta)
    return eta


def unavoidable(
    d0: Array, v_rel: Array, delta: float | Array, a_full: Array, horizon_time: float
) -> npt.NDArray[np.bool_]:
    """Pairs (P,) that cannot keep `delta` [m] (one, or one per pair): they are closer
    already, or coasting brings them closer within `horizon_time` [s] and even braking at full
    effort along the line of centres, `a_full` (P,) [m/s^2], would not stop them in time.

    Decided on the true geometry (the untilted line of centres), so that a pair sliding past
    each other is not mistaken for one that closes in.
    """
    s0 = np.linalg.norm(d0, axis=-1)
    u = d0 / np.maximum(s0, _EPS)[:, None]
    vv = np.sum(v_rel * v_rel, axis=-1)
    t_star = np.clip(-np.sum(d0 * v_rel, axis=-1) / np.maximum(vv, _EPS), 0.0, horizon_time)
    coasting = np.linalg.norm(d0 + v_rel * t_star[:, None], axis=-1)
    s_dot = np.sum(u * v_rel, axis=-1)
    braking = np.where(s_dot < 0.0, s0 - s_dot * s_dot / (2.0 * a_full), s0)
    return np.asarray((s0 < delta) | ((coasting < delta) & (braking < delta)))


def full_effort(d0: Array, max_acc: float, movers: int = 2) -> Array:
    """Largest acceleration [m/s^2] (P,) with which `movers` drones, each bounded by `max_acc`
    per axis, can push apart along the line of centres of d0 (P, 3)."""
    u = d0 / np.maximum(np.linalg.norm(d0, axis=-1), _EPS)[:, None]
    return np.asarray(movers * max_acc * np.abs(u).sum(axis=-1))


def separation_schedule(
    d0: Array,
    eta0: Array,
    v_rel: Array,
    delta_plan: float | Array,
    delta: float | Array,
    a_sep: float,
    dt: float,
    horizon: int,
    relaxed: npt.NDArray[np.bool_],
) -> Array:
    """Separation the coordination step requires, delta_ij(k), (P, N + 1) [m], for k = 0..N
    (`delta_plan` may be given per pair and step, (P, N + 1), and `delta` per pair, (P,)).

    With s(t) = eta0 . (d0 + v_rel t) + a_sep t^2 / 2, how far apart along the pair's (tilted)
    normal eta0 the pair gets by pushing apart at `a_sep` [m/s^2] from its relative position d0
    [m] and velocity v_rel [m/s] now: a pair that can keep delta ramps up to `delta_plan` along
    s(t) but never below min(delta, s(0)); an unavoidable (`relaxed`) one gets min(delta_plan,
    s(t)), the best it can do.
    """
    s0, s_dot = _along(d0, eta0, v_rel)
    t = np.arange(horizon + 1) * dt
    s = s0[:, None] + s_dot[:, None] * t[None, :] + 0.5 * a_sep * t[None, :] ** 2
    low = np.where(relaxed, 0.0, np.minimum(delta, s0))
    return np.minimum(delta_plan, np.maximum(s, low[:, None]))


def separation_floor(
    d0: Array,
    eta0: Array,
    v_rel: Array,
    delta: float | Array,
    a_sep: float,
    dt: float,
    horizon: int,
    relaxed: npt.NDArray[np.bool_],
) -> Array:
    """Distance [m] the certificate requires over each step, (P, N) (`delta` one, or one per
    pair (P,)): delta for a pair that can
    keep it; for an unavoidable one, the lowest value of min(delta, s(t)) over [kT, (k+1)T]
    (s is the parabola of `separation_schedule`; its vertex may fall inside a step)."""
    s0, s_dot = _along(d0, eta0, v_rel)
    t_lo = np.arange(horizon) * dt
    vertex = -s_dot / a_sep
    t = np.clip(vertex[:, None], t_lo[None, :], t_lo[None, :] + dt)
    s = s0[:, None] + s_dot[:, None] * t + 0.5 * a_sep * t * t
    d = np.broadcast_to(_column(delta), s.shape)
    out = np.minimum(d, np.maximum(s, 0.0))
    out[~relaxed] = d[~relaxed]
    return out


def widened_schedule(
    d0: Array, eta0: Array, v_rel: Array, delta_plan: float | Array, delta: float,
    extra: Array, a_sep: float, a_full: Array, dt: float, horizon: int,
) -> tuple[Array, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """`separation_schedule` (P, N + 1) [m] of pairs whose separations are widened by `extra`
    (P,) [m] (`delta_plan` + extra, `delta` + extra), and never below the unwidened one: a
    pair that can keep `delta` but not delta + extra is not let come closer than `delta` for
    it. Also which pairs are `unavoidable` (with `a_full` over the horizon) widened and not."""
    horizon_time = horizon * dt
    wide = unavoidable(d0, v_rel, delta + extra, a_full, horizon_time)
    schedule = separation_schedule(d0, eta0, v_rel, delta_plan + _column(extra), delta + extra,
                                   a_sep, dt, horizon, wide)
    if not np.any(extra):
        return schedule, wide, wide
    base = unavoidable(d0, v_rel, delta, a_full, horizon_time)
    unwidened = separation_schedule(d0, eta0, v_rel, delta_plan, delta, a_sep, dt, horizon, base)
    return np.maximum(schedule, unwidened), wide, base


def widened_floor(
    d0: Array, eta0: Array, v_rel: Array, delta: float, extra: Array, a_sep: float, dt: float,
    horizon: int, relaxed: npt.NDArray[np.bool_], relaxed_base: npt.NDArray[np.bool_],
) -> Array:
    """`separation_floor` (P, N) [m] of separations widened by `extra` (P,) [m], never below
    the unwidened floor (`relaxed` and `relaxed_base` as `widened_schedule` returns them)."""
    floor = separation_floor(d0, eta0, v_rel, delta + extra, a_sep, dt, horizon, relaxed)
    if not np.any(extra):
        return floor
    return np.maximum(floor, separation_floor(d0, eta0, v_rel, delta, a_sep, dt, horizon,
                                              relaxed_base))


def _column(delta: float | Array) -> float | Array:
    """A separation [m] for every pair as is, one per pair (P,) as a column (P, 1)."""
    return delta if np.ndim(delta) == 0 else np.asarray(delta, float)[:, None]


def _along(d0: Array, eta0: Array, v_rel: Array) -> tuple[Array, Array]:
    return np.sum(eta0 * d0, axis=-1), np.sum(eta0 * v_rel, axis=-1)
