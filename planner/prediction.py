"""The prediction step (seed eq. 9, section 4.1): each drone's local QP over its inputs u.

With the states eliminated through the dynamics, the QP is over u alone, it splits per axis
(the axes share dynamics and weights), and its Hessian depends only on the number of copies of
the drone's trajectory it is pulled towards (its own w plus one w_{j->i} per neighbour):

    minimise   sum_{k=1}^{N-1} (x(k) - r)' Q (x(k) - r) + sum_{k=0}^{N-1} u(k)' R u(k)
             + (x(N) - r)' Q_N (x(N) - r)
             + sum_c sum_{k=1}^{N} lambda_c(k)' (p(k) - c(k)) + rho/2 ||p(k) - c(k)||^2
    s.t.       x(k+1) = A x(k) + B u(k),  ||u(k)||_inf <= a_max.

`build_prediction` returns the QP's matrices and the box-free solution as a linear map;
`solve_prediction` applies the map and, only on the axes where the box is active, solves the
box-constrained QP exactly by an active-set method started from the box-free solution, with
OSQP (built once, updated in q, warm started) as the fallback should it not settle.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import osqp
import scipy.sparse as sp

from planner.config import PlannerConfig
from planner.exceptions import SolverError
from planner.model import DoubleIntegrator, model_for, stage_weights, terminal_weight

Array = npt.NDArray[np.float64]


@dataclass
class PredictionQP:
    """The condensed prediction QP of one drone, per axis: min 1/2 u'Hu + g'u, |u| <= a_max.

    Attributes:
        H: Hessian, (N, N); H_inv its inverse.
        Mx: Box-free map of the initial state [p0, v0] (2, 3) to u: u += Mx @ x0.
        mr: Box-free map of the reference position r (3,): u += outer(mr, r).
        Ma: Box-free map of S = sum_c (lambda_c - rho c_c), (N, 3): u += Ma @ S.
        Gx, gr, Ga: The same three maps to the gradient g (so g = Gx@x0 + outer(gr,r) + Ga@S).
        Px, Pu, Vx, Vu: Condensed dynamics (see DoubleIntegrator.rollout_matrices).
        max_acc: Box bound a_max in [m/s^2].
        n_copies: Number of copies c the drone is pulled towards (0 for the initial trajectory).
    """

    H: Array
    H_inv: Array
    Mx: Array
    mr: Array
    Ma: Array
    Gx: Array
    gr: Array
    Ga: Array
    Px: Array
    Pu: Array
    Vx: Array
    Vu: Array
    max_acc: float
    n_copies: int
    _solver: osqp.OSQP | None = field(default=None, repr=False)

    def box_solver(self) -> osqp.OSQP:
        if self._solver is None:
            n = self.H.shape[0]
            solver = osqp.OSQP()
            solver.setup(
                sp.triu(sp.csc_matrix(self.H), format="csc"),
                np.zeros(n),
                sp.identity(n, format="csc"),
                -self.max_acc * np.ones(n),
                self.max_acc * np.ones(n),
                verbose=False,
                polishing=True,
                warm_starting=True,
                eps_abs=1e-9,
                eps_rel=1e-9,
                max_iter=20000,
            )
            self._solver = solver
        return self._solver


@dataclass(frozen=True)
class PredictionResult:
    """Solution of one prediction QP.

    Attributes:
        u: Accelerations, (N, 3) [m/s^2].
        positions: p(0..N), (N + 1, 3) [m].
        velocities: v(0..N), (N + 1, 3) [m/s].
        box_active: True when OSQP was needed on at least one axis.
    """

    u: Array
    positions: Array
    velocities: Array
    box_active: bool


def build_prediction(
    config: PlannerConfig, n_copies: int, model: DoubleIntegrator | None = None
) -> PredictionQP:
    """Build the prediction QP of a drone pulled towards `n_copies` copies of its trajectory."""
    model = model or model_for(config)
    n = config.horizon
    rho = config.rho
    Q, R = stage_weights(config)
    Q_N = terminal_weight(model, Q, R)
    Px, Pu, Vx, Vu = model.rollout_matrices(n)
    # Quadratic weight on y = [p(1..N), v(1..N)] in the form 1/2 y' W y + w' y.
    wp = np.full(n, 2.0 * Q[0, 0])
    wv = np.full(n, 2.0 * Q[1, 1])
    wp[-1] = 2.0 * Q_N[0, 0]
    wv[-1] = 2.0 * Q_N[1, 1]
    wp = wp + rho * n_copies
    W = np.diag(np.concatenate([wp, wv]))
    W[n - 1, 2 * n - 1] = W[2 * n - 1, n - 1] = 2.0 * Q_N[0, 1]
    # Linear weight per unit reference position r (goal velocity is zero).
    w_r = np.zeros(2 * n)
    w_r[: n - 1] = -2.0 * Q[0, 0]
    w_r[n - 1] = -2.0 * Q_N[0, 0]
    w_r[2 * n - 1] = -2.0 * Q_N[0, 1]
    Y0 = np.vstack([Px, Vx])
    Yu = np.vstack([Pu, Vu])
    H = Yu.T @ W @ Yu + 2.0 * R * np.eye(n)
    H = 0.5 * (H + H.T)
    Gx = Yu.T @ W @ Y0
    gr = Yu.T @ w_r
    Ga = Pu.T.copy()
    H_inv = np.asarray(np.linalg.inv(H), dtype=np.float64)
    return PredictionQP(
        H=H,
        H_inv=H_inv,
        Mx=-H_inv @ Gx,
        mr=-H_inv @ gr,
        Ma=-H_inv @ Ga,
        Gx=Gx,
        gr=gr,
        Ga=Ga,
        Px=Px,
        Pu=Pu,
        Vx=Vx,
        Vu=Vu,
        max_acc=config.max_acc,
        n_copies=n_copies,
    )


def solve_prediction(
    qp: PredictionQP,
    p0: Array,
    v0: Array,
    r: Array,
    S: Array | None = None,
    guess: Array | None = None,
) -> PredictionResult:
    """Solve the prediction QP.

    Args:
        qp: From `build_prediction`.
        p0, v0: Current position [m] and velocity [m/s], (3,).
        r: Reference position [m], (3,).
        S: sum over copies c of (lambda_c - rho * c), (N, 3); None when n_copies is 0.
        guess: A previous solution u (N, 3) whose saturated steps seed the box's active set.
    """
    x0 = np.vstack([p0, v0])
    u = qp.Mx @ x0 + np.outer(qp.mr, r)
    if S is not None:
        u = u + qp.Ma @ S
    limit = qp.max_acc * (1.0 + 1e-9)
    over = np.abs(u).max(axis=0) > limit
    if over.any():
        g = qp.Gx @ x0 + np.outer(qp.gr, r)
        if S is not None:
            g = g + qp.Ga @ S
        for axis in np.flatnonzero(over):
            seed = None if guess is None else guess[:, axis]
            exact = box_active_set(qp.H, qp.H_inv, g[:, axis], qp.max_acc, u[:, axis], seed)
            u[:, axis] = exact if exact is not None else _box_osqp(qp, g[:, axis], u[:, axis])
    u = np.clip(u, -qp.max_acc, qp.max_acc)
    p = np.vstack([p0, qp.Px @ x0 + qp.Pu @ u])
    v = np.vstack([v0, qp.Vx @ x0 + qp.Vu @ u])
    return PredictionResult(u=u, positions=p, velocities=v, box_active=bool(over.any()))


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
    it does not settle (then use OSQP).

    With the variables in F fixed at their bounds b_F, the solution is
    u = u_free - H^-1[:, F] mu_F with H^-1[F, F] mu_F = u_free[F] - b_F, a solve of the size
    of the (small) active set. `guess` (a previous solution) seeds the active set. On
    termination the KKT conditions are checked, so a returned u is optimal.
    """
    d = np.diag(H)
    if guess is not None:
        bounds = np.sign(guess) * (np.abs(guess) >= bound * (1 - 1e-12))
    else:
        bounds = np.sign(u_free) * (np.abs(u_free) > bound)
    for _ in range(BOX_ITERATIONS):
        fixed = np.flatnonzero(bounds)
        if fixed.size:
            b = bounds[fixed] * bound
            mu = np.linalg.solve(H_inv[np.ix_(fixed, fixed)], u_free[fixed] - b)
            u = u_free - H_inv[:, fixed] @ mu
            u[fixed] = b
        else:
            u = u_free.copy()
        y = u - (H @ u + g) / d
        new_bounds = np.sign(y) * (np.abs(y) > bound)
        if np.array_equal(new_bounds, bounds):
            break
        bounds = new_bounds
    grad = H @ u + g
    tol = 1e-7 * (1.0 + float(np.abs(g).max()))
    ok = (
        np.all(np.abs(u) <= bound * (1 + 1e-9))
        and np.all(np.abs(grad[bounds == 0]) <= tol)
        and np.all(grad[bounds < 0] >= -tol)
        and np.all(grad[bounds > 0] <= tol)
    )
    return u if ok else None


def _box_osqp(qp: PredictionQP, g: Array, u0: Array) -> Array:
    solver = qp.box_solver()
    # OSQP reads raw memory: columns must be made contiguous.
    solver.update(q=np.ascontiguousarray(g))
    solver.warm_start(x=np.ascontiguousarray(np.clip(u0, -qp.max_acc, qp.max_acc)))
    res = solver.solve(raise_error=False)
    if res.info.status_val not in (
        osqp.SolverStatus.OSQP_SOLVED,
        osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
    ) or not np.all(np.isfinite(res.x)):
        raise SolverError("prediction", str(res.info.status))
    return np.asarray(res.x)
