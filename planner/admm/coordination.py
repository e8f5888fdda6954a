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

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import scipy.linalg
import scipy.optimize

from flightmath.log_throttle import Throttle

logger = logging.getLogger(__name__)
_throttle = Throttle(logger)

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


def _solve_lcp_nnls(G: Array, h: Array) -> Array:
    """mu >= 0 with G mu - h >= 0 and mu'(G mu - h) = 0 for a batch (B, c, c), (B, c), step
    by step, exactly by NNLS on 1/2 mu'G mu - h'mu = 1/2 ||L'mu - L^-1 h||^2 + const: slower
    per step than an active-set iteration, but it neither cycles nor minds a singular G (a
    ridge of 1e-9 keeps G factorisable when obstacle normals are dependent; it moves the
    projection by ~1e-9 m)."""
    B, c = h.shape
    mu = np.zeros_like(h)
    for b in range(B):
        L = scipy.linalg.cholesky(G[b] + 1e-9 * np.eye(c), lower=True)
        rhs = scipy.linalg.solve_triangular(L, h[b], lower=True)
        try:
            mu[b], _ = scipy.optimize.nnls(L.T, rhs, maxiter=50 * c)
        except RuntimeError as e:  # its iteration cap: the step is left unprojected
            # Safe, if less converged: the certificate, not this projection, keeps the plan
            # safe; an unprojected step only costs the ADMM an iteration's progress there.
            _throttle.warning("nnls", "coordination: NNLS gave up on a step (%s, %d rows); "
                              "that step is not projected this iteration", e, c)
    return mu


def _most_violated(candidates: npt.NDArray[np.bool_], slack: Array) -> npt.NDArray[np.bool_]:
    """Of each step's `candidates` (B, q), only the one of least `slack` (B, q)."""
    out = np.zeros_like(candidates)
    if candidates.shape[1]:
        worst = np.argmin(np.where(candidates, slack, np.inf), axis=1)
        rows = np.arange(candidates.shape[0])
        out[rows, worst] = candidates[rows, worst]
    return out


def _pivot(Eo: Array, mu: Array, active: npt.NDArray[np.bool_],
           entering: npt.NDArray[np.bool_]) -> npt.NDArray[np.bool_]:
    """The obstacle rows `active` (B, q), three per step, less the one that a row `entering`
    (one per step) replaces at that vertex: Goldfarb and Idnani's dual step. With the
    entering normal n = N' r in the active normals N, the multipliers mu - t r stay a
    solution as t grows from 0; the first to reach 0 leaves (none: the vertex stays, and the
    step is left to settle or fail). Without it, the vertex's rows and the entering one took
    turns in and out of the active set and the step never settled."""
    rows = np.arange(active.shape[0])
    three = np.argsort(~active, axis=1, kind="stable")[:, :3]
    N = np.take_along_axis(Eo, three[..., None], axis=1)  # (B, 3, 3): a normal per row
    n = Eo[rows, np.argmax(entering, axis=1)]
    try:
        r = np.linalg.solve(N.transpose(0, 2, 1), n[..., None])[..., 0]
    except np.linalg.LinAlgError:  # dependent normals at the vertex: no pivot
        return active
    ratio = np.where(r > 1e-12, np.take_along_axis(mu, three, axis=1) / np.maximum(r, 1e-12),
                     np.inf)
    leave = np.isfinite(ratio).any(axis=1)
    out = active.copy()
    out[rows[leave], three[leave, np.argmin(ratio[leave], axis=1)]] = False
    return out


def _solve_lcp_rank3(
    E: Array, h: Array, m: int, guess: npt.NDArray[np.bool_] | None = None
) -> tuple[Array, npt.NDArray[np.bool_]]:
    """The LCP of `_solve_lcp_nnls` with m neighbour rows first and q obstacle rows after:
    G = E E' + D, D = 1 on the neighbour rows, 0 on the obstacle rows.

    E (B, c, 3) has rank at most 3 per step. With x = E_a' mu_a, an active neighbour row
    gives mu_j = h_j - eta_j' x (Woodbury) and an active obstacle row eta_o' x = h_o, so each
    active-set solve is one of size 3 + (the active obstacle rows) whatever the number of
    neighbours and of inactive obstacle rows. Each step
    iterates until its own active set settles (the settled ones drop out of the batch).
    Returns mu and which steps settled on a valid solution (`coordinate_many` solves the
    others by NNLS).
    """
    B, c = h.shape
    q = c - m
    active = h > _TOL
    if q:  # (with no obstacle rows, what follows for them is a no-op on empty arrays)
        active[:, m:] = _most_violated(active[:, m:], -h[:, m:])
    if guess is not None:
        active = active | guess
    neighbour = np.arange(c) < m
    eye3 = np.eye(3)
    mu_out = np.zeros_like(h)
    ok_out = np.zeros(B, dtype=bool)
    todo = np.arange(B)  # steps still iterating
    Ew, hw = E, h
    for _ in range(ACTIVE_SET_ITERATIONS):
        b = todo.size
        En, Eo = Ew[:, :m], Ew[:, m:]
        an, ao = active[:, :m], active[:, m:]
        # matmul rather than einsum: several times faster on these small batched shapes.
        Ena = En * an[..., None]
        EnaT = Ena.transpose(0, 2, 1)
        M = eye3 + EnaT @ Ena
        r = EnaT @ np.where(an, hw[:, :m], 0.0)[..., None]
        # Only the active obstacle rows enter the KKT system (an inactive one is an identity
        # row giving mu_o = 0): a (3 + a)-sized solve for a of the q rows active, not
        # (3 + q) (q is ~90 separating planes for a drone of a capped or partial graph).
        count = ao.sum(axis=1) if q else None
        width = int(count.max()) if count is not None else 0
        try:
            if width == 0:  # no obstacle row active: a 3x3 solve
                x = np.linalg.solve(M, r)[..., 0]
            else:
                order = np.argsort(~ao, axis=1, kind="stable")[:, :width]  # active rows first
                assert count is not None
                valid = np.arange(width)[None] < count[:, None]
                Eoa = np.take_along_axis(Eo, order[..., None], axis=1) * valid[..., None]
                hoa = np.where(valid, np.take_along_axis(hw[:, m:], order, axis=1), 0.0)
                eye_a = np.eye(width, dtype=bool)[None]
                K = np.zeros((b, 3 + width, 3 + width))
                K[:, :3, :3] = M
                K[:, :3, 3:] = -Eoa.transpose(0, 2, 1)
                K[:, 3:, :3] = Eoa
                K[:, 3:, 3:] = np.where(valid[:, :, None] & eye_a, -RIDGE, 0.0) + \
                    np.where(~valid[:, :, None] & eye_a, 1.0, 0.0)
                rhs = np.concatenate([r[..., 0], hoa], axis=1)
                sol = np.linalg.solve(K, rhs[..., None])[..., 0]
                x = sol[:, :3]
        except np.linalg.LinAlgError:
            return np.maximum(mu_out, 0.0), ok_out
        mu = np.zeros_like(hw)
        mu[:, :m] = np.where(an, hw[:, :m] - (En @ x[..., None])[..., 0], 0.0)
        if width:
            mu_o = np.zeros((b, q))
            np.put_along_axis(mu_o, order, np.where(valid, sol[:, 3:], 0.0), axis=1)
            mu[:, m:] = mu_o
        # slack = G mu - h with G = E E' + D, and E' mu = x on the active rows
        slack = np.where(neighbour, mu, 0.0) + (Ew @ x[..., None])[..., 0] - hw
        new_active = np.where(active, mu > _TOL, slack < -1e-10)
        if q:
            # Obstacle rows join one at a time, the most violated first: they have no
            # diagonal of their own in G, so more than three active ones on w_i's three
            # dimensions make the system singular (all of many violated planes at once never
            # settled).
            staying = active[:, m:] & new_active[:, m:]
            entering = _most_violated(~active[:, m:] & new_active[:, m:], slack[:, m:])
            # At a vertex (three obstacle rows active), the entering row replaces one of them.
            vertex = (staying.sum(axis=1) == 3) & entering.any(axis=1)
            if vertex.any():
                staying[vertex] = _pivot(Eo[vertex], mu[vertex, m:], staying[vertex],
                                         entering[vertex])
            new_active[:, m:] = staying | entering
        settled = (new_active == active).all(axis=1)
        if settled.any():
            done = todo[settled]
            mu_out[done] = mu[settled]
            # A valid solution: mu >= 0, slack >= 0, and slack = 0 on the active rows (a
            # singular system of dependent obstacle rows settles on huge mu that miss it).
            ok_out[done] = (mu[settled] >= -1e-9).all(axis=1) & \
                (slack[settled] >= -1e-8).all(axis=1) & \
                (np.abs(np.where(active[settled], slack[settled], 0.0)) <= 1e-8).all(axis=1)
            keep = ~settled
            todo, Ew, hw, active = todo[keep], Ew[keep], hw[keep], new_active[keep]
            if not todo.size:
                break
        else:
            active = new_active
    return np.maximum(mu_out, 0.0), ok_out


@dataclass(frozen=True)
class Projection:
    """One agent's coordination QP (see the module docstring).

    Attributes:
        a: Own target, (N, 3) [m].
        b: Neighbours' targets, (m, N, 3) [m].
        eta: Unit normals eta_ij(k), oriented from neighbour j to this drone, (m, N, 3).
        delta: Required separations, (m, N) [m].
        eta_obstacles, obstacles, delta_obstacles: The same for q obstacles with fixed
            positions o(k), (q, N, 3), (q, N, 3), (q, N).
        guess: A starting active set (the previous iteration's mu > 0), (m + q, N).
    """

    a: Array
    b: Array
    eta: Array
    delta: Array
    eta_obstacles: Array | None = None
    obstacles: Array | None = None
    delta_obstacles: Array | None = None
    guess: npt.NDArray[np.bool_] | None = None

    def rows(self) -> tuple[Array, Array, Array, Array]:
        """Neighbour and obstacle rows per step: E (N, m, 3), h (N, m), E_o (N, q, 3),
        h_o (N, q), with h = d - C z0 at z0 = (a, b)."""
        En = self.eta.transpose(1, 0, 2)
        hn = (self.delta - np.einsum("jkd,jkd->jk", self.eta, self.a[None] - self.b)).T
        n = self.a.shape[0]
        if self.obstacles is None or self.eta_obstacles is None \
                or self.delta_obstacles is None:
            return En, hn, np.zeros((n, 0, 3)), np.zeros((n, 0))
        Eo = self.eta_obstacles.transpose(1, 0, 2)
        ho = (self.delta_obstacles - np.einsum(
            "okd,okd->ok", self.eta_obstacles, self.a[None] - self.obstacles)).T
        return En, hn, Eo, ho


def _solve_lcp(E: Array, h: Array, m: int,
               guess: npt.NDArray[np.bool_] | None = None) -> Array:
    """The projection's multipliers mu (B, c) of rows E (B, c, 3), h (B, c), m neighbour rows
    first: by `_solve_lcp_rank3`, and by NNLS on G = E E' + D where that fails."""
    solved, ok = _solve_lcp_rank3(E, h, m, guess)
    if not ok.all():
        bad = ~ok
        G = E[bad] @ E[bad].transpose(0, 2, 1)
        own = np.sum(E[bad, :m] ** 2, axis=-1)  # |eta_j|^2 from the w_{i->j} block
        idx = np.arange(m)
        G[:, idx, idx] += own
        # Where the rank-3 method fails, the system is near-singular (the cases looked at
        # had four or more active obstacle rows on w_i's three dimensions), and a general
        # active set there often cycled before its own NNLS fallback: NNLS at once (a dense
        # 100-drone swap, 6 rounds: 2706 such steps, 3.7 s in the general active set, ~0.5 s
        # by NNLS).
        solved[bad] = _solve_lcp_nnls(G, h[bad])
    return solved


WEDGE_FACTOR = 3.0
"""A step's projection that moves the drone's own copy further than this many times the
deepest violation at its target (and more than `WEDGE_MIN`) is taken for a wedge of its
fixed half-spaces rather than a place to fly to (`_unwedge`)."""
WEDGE_MIN = 0.5
"""[m] Projections that move the own copy less than this are always kept."""


def _unwedge(E: Array, h: Array, mu: Array, steps: npt.NDArray[np.intp], m: int) -> None:
    """Where the fixed half-spaces (obstacle rows) of a step meet in a thin wedge, the nearest
    point of their intersection can be tens of metres away (a silent drone's plane and a
    static obstacle's with nearly opposite normals), and the ADMM copied it: plans flew off
    to the fence and stayed there. Those steps (of `steps`, rows of E (B, c, 3), h (B, c),
    mu (B, c), m neighbour rows first) are projected onto their neighbour rows alone, in
    place: the prediction keeps the half-spaces as rows of its own and the certificate
    checks the plan, so a step left to them costs the ADMM only that step's coupling."""
    if not steps.size or E.shape[1] == m:
        return
    Es, hs, mus = E[steps], h[steps], mu[steps]
    move = np.linalg.norm((mus[:, None, :] @ Es)[:, 0], axis=-1)
    deepest = np.maximum(hs.max(axis=1), 0.0)
    wedge = move > np.maximum(WEDGE_MIN, WEDGE_FACTOR * deepest)
    if not wedge.any():
        return
    rows = steps[wedge]
    fixed = np.zeros((rows.size, E.shape[1]))
    if m:
        fixed[:, :m] = _solve_lcp(E[rows, :m], h[rows, :m], m)
    mu[rows] = fixed


def coordinate_many(problems: Sequence[Projection]) -> list[CoordinationResult]:
    """Solve several agents' projections at once (the same results as one by one: each step
    is its own small problem; stacking them only shares the numpy calls).

    Every agent's rows are padded to the largest numbers of neighbours and obstacles with
    rows that can never be active (zero normal, h = -1).
    """
    if not problems:
        return []
    rows = [pr.rows() for pr in problems]
    n = problems[0].a.shape[0]
    m_max = max(r[1].shape[1] for r in rows)
    q_max = max(r[3].shape[1] for r in rows)
    K, c = len(problems), m_max + q_max
    if K == 1:  # one agent (its own process): no padding, the same rows
        En, hn, Eo, ho = rows[0]
        E = np.concatenate([En, Eo], axis=1)
        h = np.concatenate([hn, ho], axis=1)
        g0 = problems[0].guess
        guess = np.zeros((n, c), dtype=bool) if g0 is None else np.ascontiguousarray(g0.T)
    else:
        E = np.zeros((K, n, c, 3))
        h = np.full((K, n, c), -1.0)
        guess = np.zeros((K, n, c), dtype=bool)
        for k, ((En, hn, Eo, ho), pr) in enumerate(zip(rows, problems)):
            m, q = hn.shape[1], ho.shape[1]
            E[k, :, :m], h[k, :, :m] = En, hn
            E[k, :, m_max:m_max + q], h[k, :, m_max:m_max + q] = Eo, ho
            if pr.guess is not None:
                guess[k, :, :m] = pr.guess[:m].T
                guess[k, :, m_max:m_max + q] = pr.guess[m:].T
        E, h, guess = E.reshape(K * n, c, 3), h.reshape(K * n, c), guess.reshape(K * n, c)
    mu = np.zeros((K * n, c))
    violated = np.flatnonzero((h > _TOL).any(axis=1))
    if violated.size:
        mu[violated] = _solve_lcp(E[violated], h[violated], m_max, guess[violated])
        _unwedge(E, h, mu, violated, m_max)
    mu = mu.reshape(K, n, c)
    if K == 1:
        pr = problems[0]
        m = m_max
        w = pr.a + (mu[0][:, None, :] @ E)[:, 0]
        w_to = pr.b - mu[0, :, :m].T[:, :, None] * pr.eta
        return [CoordinationResult(w=w, w_to=w_to, mu=mu[0].T,
                                   active=int((mu[0] > _TOL).sum()))]
    out = []
    for k, ((En, hn, Eo, ho), pr) in enumerate(zip(rows, problems)):
        m, q = hn.shape[1], ho.shape[1]
        mu_k = np.concatenate([mu[k, :, :m], mu[k, :, m_max:m_max + q]], axis=1)  # (N, m + q)
        E_k = np.concatenate([En, Eo], axis=1)
        w = pr.a + (mu_k[:, None, :] @ E_k)[:, 0]
        w_to = pr.b - mu_k[:, :m].T[:, :, None] * pr.eta
        out.append(CoordinationResult(w=w, w_to=w_to, mu=mu_k.T,
                                      active=int((mu_k > _TOL).sum())))
    return out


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
    """Project (a, b) onto the linearised collision constraints, step by step (the fields
    are those of `Projection`)."""
    return coordinate_many(
        [Projection(a, b, eta, delta, eta_obstacles, obstacles, delta_obstacles, guess)]
    )[0]
