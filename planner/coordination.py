"""The coordination step (seed eq. 10 and 14): the collision-free copies w_i and w_{i->j}.

Completing the square, agent i's coordination QP is a Euclidean projection:

    minimise  ||w_i - a||^2 + sum_j ||w_{i->j} - b_j||^2,   a = p_i + lambda_i / rho,
                                                              b_j = p_j + lambda_{i->j} / rho
    s.t.      eta_ij(k)' (w_i(k) - w_{i->j}(k)) >= delta_ij(k)     for each neighbour j
              eta_io(k)' (w_i(k) - o(k))         >= delta_io(k)     for each obstacle o

Its Hessian is diagonal and each constraint couples one time step only, so it splits into N
tiny projections, one per step, each onto at most (neighbours + obstacles) half-spaces. The
projection's dual is a small linear complementarity problem in mu >= 0 with Gram matrix
G = C C'; all steps are solved at once by a batched primal-dual active-set method, which is
exact on termination, with scipy's NNLS as a per-step safety net.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize

Array = npt.NDArray[np.float64]

ACTIVE_SET_ITERATIONS = 25
RIDGE = 1e-12
_TOL = 1e-12


@dataclass(frozen=True)
class CoordinationResult:
    """Solution of one coordination step.

    Attributes:
        w: Own collision-free copy, (N, 3) [m] for steps 1..N.
        w_to: Copies of the neighbours' trajectories, (m, N, 3) [m].
        mu: Multipliers of the constraints, (m + q, N): neighbours first, then obstacles.
        active: Number of active constraints.
    """

    w: Array
    w_to: Array
    mu: Array
    active: int


def _solve_lcp(G: Array, h: Array, guess: npt.NDArray[np.bool_] | None = None) -> Array:
    """mu >= 0 with G mu - h >= 0 and mu'(G mu - h) = 0 for a batch (B, c, c), (B, c).

    `guess` is a starting active set (e.g. the previous ADMM iteration's), (B, c).
    """
    B, c = h.shape
    active = h > _TOL
    if guess is not None:
        active = active | guess
    eye = np.eye(c, dtype=bool)
    mu = np.zeros_like(h)
    for _ in range(ACTIVE_SET_ITERATIONS):
        both = active[:, :, None] & active[:, None, :]
        # A tiny ridge: obstacle rows touch only w_i (3 dimensions), so G is singular when
        # two obstacle normals are parallel; the NNLS safety net below fixes what it perturbs.
        Gm = np.where(both, G, 0.0) + np.where(eye[None] & ~active[:, :, None], 1.0, 0.0)
        Gm = Gm + RIDGE * eye[None]
        try:
            mu = np.linalg.solve(Gm, np.where(active, h, 0.0)[..., None])[..., 0]
        except np.linalg.LinAlgError:
            mu = np.full_like(h, -1.0)  # marks every step for the safety net
            break
        mu = np.where(active, mu, 0.0)
        slack = (G @ mu[..., None])[..., 0] - h
        new_active = np.where(active, mu > _TOL, slack < -1e-10)
        if np.array_equal(new_active, active):
            break
        active = new_active
    slack = (G @ mu[..., None])[..., 0] - h
    bad = (mu < -1e-9).any(axis=1) | (slack < -1e-8).any(axis=1)
    for b in np.flatnonzero(bad):
        # Cycling is possible for a general Gram matrix: solve that step exactly by NNLS on
        # 1/2 mu'G mu - h'mu = 1/2 ||L'mu - L^-1 h||^2 + const.
        # (a ridge of 1e-9 keeps a singular G, parallel obstacle normals, factorisable; it
        # moves the projection by about 1e-9 m)
        L = scipy.linalg.cholesky(G[b] + 1e-9 * np.eye(c), lower=True)
        rhs = scipy.linalg.solve_triangular(L, h[b], lower=True)
        mu[b], _ = scipy.optimize.nnls(L.T, rhs)
    return np.maximum(mu, 0.0)


def _solve_lcp_rank3(
    E: Array, h: Array, m: int, guess: npt.NDArray[np.bool_] | None = None
) -> Array | None:
    """The LCP of `_solve_lcp` with m neighbour rows first and q obstacle rows after:
    G = E E' + D, D = 1 on the neighbour rows, 0 on the obstacle rows.

    E (B, c, 3) has rank at most 3 per step. With x = E_a' mu_a, an active neighbour row
    gives mu_j = h_j - eta_j' x (Woodbury) and an active obstacle row eta_o' x = h_o, so each
    active-set solve is one of size 3 + q whatever the number of neighbours. Returns None if
    the active set does not settle (then the general method is used).
    """
    B, c = h.shape
    q = c - m
    active = h > _TOL
    if guess is not None:
        active = active | guess
    En, Eo = E[:, :m], E[:, m:]
    Et = E.transpose(0, 2, 1)
    neighbour = np.arange(c) < m
    eye3 = np.eye(3)
    mu = np.zeros_like(h)
    # matmul rather than einsum: several times faster on these small batched shapes.
    eye_q = np.eye(q, dtype=bool)[None]
    for _ in range(ACTIVE_SET_ITERATIONS):
        an, ao = active[:, :m], active[:, m:]
        Ena = En * an[..., None]
        EnaT = Ena.transpose(0, 2, 1)
        M = eye3 + EnaT @ Ena
        r = EnaT @ np.where(an, h[:, :m], 0.0)[..., None]
        try:
            if q == 0:  # neighbours only: a 3x3 solve
                x = np.linalg.solve(M, r)[..., 0]
            else:
                Eoa = Eo * ao[..., None]
                K = np.zeros((B, 3 + q, 3 + q))
                K[:, :3, :3] = M
                K[:, :3, 3:] = -Eoa.transpose(0, 2, 1)
                K[:, 3:, :3] = Eoa
                K[:, 3:, 3:] = np.where(ao[:, :, None] & eye_q, -RIDGE, 0.0) + \
                    np.where(~ao[:, :, None] & eye_q, 1.0, 0.0)
                rhs = np.concatenate([r[..., 0], np.where(ao, h[:, m:], 0.0)], axis=1)
                sol = np.linalg.solve(K, rhs[..., None])[..., 0]
                x = sol[:, :3]
        except np.linalg.LinAlgError:
            return None
        mu = np.zeros_like(h)
        mu[:, :m] = np.where(an, h[:, :m] - (En @ x[..., None])[..., 0], 0.0)
        if q:
            mu[:, m:] = np.where(ao, sol[:, 3:], 0.0)
        # slack = G mu - h with G = E E' + D
        slack = np.where(neighbour, mu, 0.0) + (E @ (Et @ mu[..., None]))[..., 0] - h
        new_active = np.where(active, mu > _TOL, slack < -1e-10)
        if np.array_equal(new_active, active):
            ok = (mu >= -1e-9).all() and (slack >= -1e-8).all()
            return np.maximum(mu, 0.0) if ok else None
        active = new_active
    return None


def coordinate(
    a: Array,
    b: Array,
    eta: Array,
    delta: Array,
    eta_obstacles: Array | None = None,
    obstacles: Array | None = None,
    delta_obstacles: Array | None = None,
    guess: npt.NDArray[np.bool_] | None = None,
) -> CoordinationResult:
    """Project (a, b) onto the linearised collision constraints, step by step.

    Args:
        a: Own target, (N, 3) [m].
        b: Neighbours' targets, (m, N, 3) [m].
        eta: Unit normals eta_ij(k), oriented from neighbour j to this drone, (m, N, 3).
        delta: Required separations, (m, N) [m].
        eta_obstacles, obstacles, delta_obstacles: The same for q obstacles with fixed
            positions o(k), (q, N, 3), (q, N, 3), (q, N).
    """
    m = b.shape[0]
    normals = [eta]
    # h = d - C z0 at z0 = (a, b).
    parts = [delta - np.einsum("jkd,jkd->jk", eta, a[None] - b)]
    if obstacles is not None and eta_obstacles is not None and delta_obstacles is not None:
        normals.append(eta_obstacles)
        parts.append(delta_obstacles - np.einsum("okd,okd->ok", eta_obstacles, a[None] - obstacles))
    E = np.concatenate(normals, axis=0).transpose(1, 0, 2)  # (N, c, 3)
    h = np.concatenate(parts, axis=0).T  # (N, c)
    n_steps, c = h.shape
    mu = np.zeros((n_steps, c))
    violated = (h > _TOL).any(axis=1)
    if violated.any():
        Ev = E[violated]
        hint = None if guess is None else guess.T[violated]
        solved = _solve_lcp_rank3(Ev, h[violated], m, hint)
        if solved is None:
            G = Ev @ Ev.transpose(0, 2, 1)
            own = np.sum(Ev[:, :m] ** 2, axis=-1)  # |eta_j|^2 from the w_{i->j} block
            idx = np.arange(m)
            G[:, idx, idx] += own
            solved = _solve_lcp(G, h[violated], hint)
        mu[violated] = solved
    w = a + (mu[:, None, :] @ E)[:, 0]
    w_to = b - mu[:, :m].T[:, :, None] * eta
    return CoordinationResult(w=w, w_to=w_to, mu=mu.T, active=int((mu > _TOL).sum()))
