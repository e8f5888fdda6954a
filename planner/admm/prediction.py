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

import functools
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt
import osqp
import scipy.sparse as sp

from planner.admm.area_rows import AreaRows
from planner.admm.area_solve import batch_violations, solve_with_rows
from planner.admm.box_qp import box_active_set_many
from planner.admm.model import DoubleIntegrator, model_for, stage_weights, terminal_weight
from planner.config import PlannerConfig
from planner.exceptions import SolverError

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
    _factor: Array | None = field(default=None, repr=False)

    def inverse_factor(self) -> Array:
        """R^-1 with H = R'R (R upper triangular): quadprog's factorised Hessian, once."""
        if self._factor is None:
            self._factor = np.asarray(np.linalg.inv(np.linalg.cholesky(self.H).T))
        return self._factor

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
        area_active: True when the flight area's rows (planner/admm/area_rows.py) were.
    """

    u: Array
    positions: Array
    velocities: Array
    box_active: bool
    area_active: bool = False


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


class RoundTerms:
    """The parts of a prediction that do not change while its QP, p0, v0, r and area rows do
    not (an agent's whole round): the initial state x0 = [p0, v0] and its maps. Computed at
    the first solve that needs them and kept, so an iteration computes only what S changes
    (the same operations in the same order: the same bits). Its owner makes a new one when
    any of those changes."""

    def __init__(self) -> None:
        self._x0: Array | None = None
        self._free: Array | None = None
        self._grad: Array | None = None
        self._rollout: tuple[Array, Array] | None = None
        self._area: tuple[Array, Array] | None = None

    def x0(self, call: PredictionCall) -> Array:
        if self._x0 is None:
            self._x0 = np.vstack([call.p0, call.v0])
        return self._x0

    def free(self, call: PredictionCall) -> Array:
        """Mx x0 + mr r', the box-free u without the copies (read only)."""
        if self._free is None:
            self._free = call.qp.Mx @ self.x0(call) + np.outer(call.qp.mr, call.r)
        return self._free

    def grad(self, call: PredictionCall) -> Array:
        """Gx x0 + gr r', the gradient without the copies (read only)."""
        if self._grad is None:
            self._grad = call.qp.Gx @ self.x0(call) + np.outer(call.qp.gr, call.r)
        return self._grad

    def rollout(self, call: PredictionCall) -> tuple[Array, Array]:
        """Px x0, Vx x0: the model's positions and velocities with no input."""
        if self._rollout is None:
            x0 = self.x0(call)
            self._rollout = (call.qp.Px @ x0, call.qp.Vx @ x0)
        return self._rollout

    def area(self, call: PredictionCall, area: AreaRows) -> tuple[Array, Array]:
        """The same on the area rows' (exact) rollout."""
        if self._area is None:
            x0 = self.x0(call)
            self._area = (area.const_p(x0), area.const_v(x0))
        return self._area


@dataclass(frozen=True)
class PredictionCall:
    """The data of one prediction solve (see `solve_prediction`); `terms`, when given, is
    kept by the caller for the calls of a round (see RoundTerms)."""

    qp: PredictionQP
    p0: Array
    v0: Array
    r: Array
    S: Array | None = None
    guess: Array | None = None
    area: AreaRows | None = None
    terms: RoundTerms | None = None


def own_prediction(config: PlannerConfig, n_copies: int) -> PredictionQP:
    """`build_prediction`'s QP with its matrices shared by every caller in the process (built
    once per settings and copy count) and an OSQP solver of the caller's own."""
    return replace(_shared_prediction(config, n_copies), _solver=None)


@functools.lru_cache(maxsize=256)
def _shared_prediction(config: PlannerConfig, n_copies: int) -> PredictionQP:
    return build_prediction(config, n_copies)


def solve_prediction(
    qp: PredictionQP,
    p0: Array,
    v0: Array,
    r: Array,
    S: Array | None = None,
    guess: Array | None = None,
    area: AreaRows | None = None,
) -> PredictionResult:
    """Solve the prediction QP.

    Args:
        qp: From `build_prediction`.
        p0, v0: Current position [m] and velocity [m/s], (3,).
        r: Reference position [m], (3,).
        S: sum over copies c of (lambda_c - rho * c), (N, 3); None when n_copies is 0.
        guess: A previous solution u (N, 3) whose saturated steps seed the box's active set.
        area: The flight area's rows of this drone (planner/admm/area_rows.py), if any.
    """
    return solve_predictions([PredictionCall(qp, p0, v0, r, S, guess, area)])[0]


def solve_predictions(calls: Sequence[PredictionCall]) -> list[PredictionResult]:
    """Several prediction QPs at once (the same results as one by one): the box-free maps
    per call, then the axes where the box is active all in one batched active-set solve."""
    us: list[Array] = []
    box: list[tuple[int, int, Array]] = []  # (call, axis, gradient g of that axis)
    terms = [RoundTerms() if call.terms is None else call.terms for call in calls]
    for c, call in enumerate(calls):
        qp, S = call.qp, call.S
        free = terms[c].free(call)
        u = free + qp.Ma @ S if S is not None else free.copy()  # written to below
        us.append(u)
        limit = qp.max_acc * (1.0 + 1e-9)
        over = np.flatnonzero(np.abs(u).max(axis=0) > limit)
        if over.size:
            g = terms[c].grad(call)
            if S is not None:
                g = g + qp.Ga @ S
            box += [(c, int(axis), g[:, axis]) for axis in over]
    if box:
        qps = [calls[c].qp for c, _, _ in box]
        guesses = [calls[c].guess for c, _, _ in box]
        n = us[0].shape[0]
        seed = np.zeros((len(box), n))
        has_seed = np.zeros(len(box), dtype=bool)
        for b, ((_, axis, _), guess) in enumerate(zip(box, guesses)):
            if guess is not None:
                seed[b], has_seed[b] = guess[:, axis], True
        exact, ok = box_active_set_many(
            np.stack([qp.H for qp in qps]), np.stack([qp.H_inv for qp in qps]),
            np.stack([g for _, _, g in box]), calls[box[0][0]].qp.max_acc,
            np.stack([us[c][:, axis] for c, axis, _ in box]), seed, has_seed,
        )
        for b, (c, axis, g) in enumerate(box):
            us[c][:, axis] = exact[b] if ok[b] else _box_osqp(calls[c].qp, g, us[c][:, axis])
    boxed = {c for c, _, _ in box}
    rolled = []
    for call, u, t in zip(calls, us, terms):
        qp = call.qp
        u = np.clip(u, -qp.max_acc, qp.max_acc)
        px, vx = t.rollout(call)
        p = np.vstack([call.p0, px + qp.Pu @ u])
        v = np.vstack([call.v0, vx + qp.Vu @ u])
        rolled.append((u, p, v))
    # The area's rows of every call at once (planner/admm/area_rows.py), on the exact rollout
    # (the plan that is flown: the model's own unless it is the seed's Euler one).
    checked: list[int] = []
    areas: list[AreaRows] = []
    motions: list[tuple[Array, Array]] = []
    for c, call in enumerate(calls):
        area = call.area
        if area is None:
            continue
        u, p, v = rolled[c]
        checked.append(c)
        areas.append(area)
        if area.Pu is call.qp.Pu:
            motions.append((p, v))
        else:
            cp, cv = terms[c].area(call, area)
            motions.append((np.vstack([call.p0, cp + area.Pu @ u]),
                            np.vstack([call.v0, cv + area.Vu @ u])))
    broken = dict(zip(checked, batch_violations(areas, motions)))
    out = []
    for c, (call, (u, p, v)) in enumerate(zip(calls, rolled)):
        qp = call.qp
        area = call.area
        active = False
        if area is not None and broken[c]:
            g = terms[c].grad(call)
            if call.S is not None:
                g = g + qp.Ga @ call.S
            with_rows = solve_with_rows(qp.inverse_factor(), g, qp.max_acc, area, u)
            if with_rows is not None:
                u, active = with_rows, True
                px, vx = terms[c].rollout(call)
                p = np.vstack([call.p0, px + qp.Pu @ u])
                v = np.vstack([call.v0, vx + qp.Vu @ u])
        out.append(PredictionResult(u=u, positions=p, velocities=v, box_active=c in boxed,
                                    area_active=active))
    return out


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
