"""The prediction QP under its box alone (||u||_inf <= max_acc): an exact active-set solve,
one problem or a batch of them, faster than OSQP for the horizon's few dozen inputs; the
prediction (planner/admm/prediction.py) falls back to OSQP where it does not settle."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

BOX_ITERATIONS = 20


def box_active_set(
    H: Array,
    H_inv: Array,
    g: Array,
    bound: float,
    u_free: Array,
    guess: Array | None = None,
) -> Array | None:
    """Exact solution of min 1/2 u'Hu + g'u s.t. |u| <= bound by a primal-dual active-set
    (semismooth Newton) method started from the box-free solution u_free = -H^-1 g; None if
    it does not settle (then use OSQP). One problem of `box_active_set_many`."""
    seed = np.zeros_like(u_free) if guess is None else guess
    u, ok = box_active_set_many(
        H[None], H_inv[None], g[None], bound, u_free[None], seed[None],
        np.array([guess is not None]),
    )
    return u[0] if ok[0] else None


def box_active_set_many(
    H: Array,
    H_inv: Array,
    g: Array,
    bound: float,
    u_free: Array,
    guess: Array,
    has_guess: npt.NDArray[np.bool_],
) -> tuple[Array, npt.NDArray[np.bool_]]:
    """`box_active_set` for a batch of P problems: H, H_inv (P, N, N), g, u_free, guess
    (P, N); returns u (P, N) and which problems it solved (KKT checked).

    With the variables in F fixed at their bounds b_F, the solution is
    u = u_free - H^-1[:, F] mu_F with H^-1[F, F] mu_F = u_free[F] - b_F. Here that solve is
    of full size with identity rows outside F, so problems with different active sets share
    one batched solve; each problem iterates until its own active set settles. `guess` (a
    previous solution, where `has_guess`) seeds the active set.
    """
    P, n = u_free.shape
    d = np.diagonal(H, axis1=1, axis2=2)
    from_guess = np.sign(guess) * (np.abs(guess) >= bound * (1 - 1e-12))
    from_free = np.sign(u_free) * (np.abs(u_free) > bound)
    bounds = np.where(has_guess[:, None], from_guess, from_free)
    u_out = np.zeros_like(u_free)
    bounds_out = np.zeros_like(u_free)
    todo = np.arange(P)
    eye = np.eye(n, dtype=bool)[None]
    Hw, Hiw, gw, uf, dw = H, H_inv, g, u_free, d
    u = u_free
    for it in range(BOX_ITERATIONS):
        F = bounds != 0
        A = np.where(F[:, :, None] & F[:, None, :], Hiw, 0.0) + (eye & ~F[:, :, None])
        b = bounds * bound
        mu = np.linalg.solve(A, np.where(F, uf - b, 0.0)[..., None])[..., 0]
        u = np.where(F, b, uf - (Hiw @ mu[..., None])[..., 0])
        y = u - ((Hw @ u[..., None])[..., 0] + gw) / dw
        new_bounds = np.sign(y) * (np.abs(y) > bound)
        settled = (new_bounds == bounds).all(axis=1)
        last = it == BOX_ITERATIONS - 1
        done = settled | last
        if done.any():
            u_out[todo[done]] = u[done]
            bounds_out[todo[done]] = bounds[done]
            keep = ~done
            todo, Hw, Hiw, gw, uf, dw = (x[keep] for x in (todo, Hw, Hiw, gw, uf, dw))
            bounds = new_bounds[keep]
            if not todo.size:
                break
        else:
            bounds = new_bounds
    grad = (H @ u_out[..., None])[..., 0] + g
    tol = 1e-7 * (1.0 + np.abs(g).max(axis=1))[:, None]
    ok = (
        (np.abs(u_out) <= bound * (1 + 1e-9)).all(axis=1)
        & np.where(bounds_out == 0, np.abs(grad) <= tol, True).all(axis=1)
        & np.where(bounds_out < 0, grad >= -tol, True).all(axis=1)
        & np.where(bounds_out > 0, grad <= tol, True).all(axis=1)
    )
    return u_out, np.asarray(ok, dtype=bool)
