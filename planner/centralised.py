"""A centralised solve of one round's linearised problem: the baseline the ADMM is judged by.

After `Agent.linearise`, a round's ADMM solves one convex problem: every drone's prediction QP
(planner/prediction.py, without the ADMM's lambda and rho terms, i.e. with no copies) joined,
subject to each drone's input box, the coupled pairs' linearised constraints

    eta_ij(k)' (p_i(k) - p_j(k)) >= delta_ij(k),   k = 1..N

and each drone's own constraints (planner/constraints.py: lost vehicles, committed plans it
plans around, separating planes) eta(k)' (p_i(k) - o(k)) >= delta(k). `build_centralised`
writes that problem as one sparse QP over all drones' inputs, from the agents' own data (so it
is exactly the round they solved), and `solve_centralised` solves it with OSQP.

Cost: `prediction_cost` is the prediction QP's objective of an input sequence u flown from the
round's state (p0, v0) towards the round's reference r,

    J(u) = sum_{k=1}^{N-1} (x(k) - r)' Q (x(k) - r) + sum_{k=0}^{N-1} R u(k)'u(k)
         + (x(N) - r)' Q_N (x(N) - r),    x = (p, v) per axis, r at rest,

on the planning model; the QP's 1/2 u'Hu + g'u is J(u) - J(0).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt
import osqp
import scipy.sparse as sp

from planner.config import PlannerConfig
from planner.exceptions import SolverError
from planner.model import model_for, stage_weights, terminal_weight
from planner.prediction import PredictionQP, build_prediction

Array = npt.NDArray[np.float64]


class LinearisedAgent(Protocol):
    """What the builder reads of a `planner.admm.Agent` after `linearise` (its round's data).

    p0, v0, r: state [m], [m/s] and reference [m], (3,); coupled: the neighbours j it is
    coupled with, eta (len(coupled), N, 3) and delta (len(coupled), N) [m] their constraints
    on p(1..N) from its side; fixed: its own constraints (eta, o [m], delta [m]).
    """

    @property
    def p0(self) -> Array: ...
    @property
    def v0(self) -> Array: ...
    @property
    def r(self) -> Array: ...
    @property
    def coupled(self) -> Sequence[int]: ...
    @property
    def eta(self) -> Array: ...
    @property
    def delta(self) -> Array: ...
    @property
    def fixed(self) -> _Fixed: ...


class _Fixed(Protocol):
    @property
    def eta(self) -> Array: ...
    @property
    def o(self) -> Array: ...
    @property
    def delta(self) -> Array: ...


@dataclass(frozen=True)
class CentralisedQP:
    """min 1/2 x'Px + q'x s.t. lower <= A x <= upper, over every drone's inputs.

    Attributes:
        drones: The drones, in the order of the variables.
        horizon: N.
        P: Hessian, sparse (3MN, 3MN), block-diagonal: one H per drone and axis.
        q: Gradient (3MN,).
        A: Constraint matrix (rows: pair constraints, own constraints, then the input box).
        lower, upper: Its bounds (upper is inf on the separation rows).
        constant: sum over drones of J(0), so that the total cost is 1/2 x'Px + q'x + constant.
        pairs: The coupled pairs (i, j), i < j, one block of N rows each.
        own_rows: Rows of the drones' own constraints.
        max_acc: The input box bound [m/s^2].

    Variable of drone drones[d], axis a (0 x, 1 y, 2 z), step k: index (3 d + a) N + k.
    """

    drones: tuple[int, ...]
    horizon: int
    P: sp.csc_matrix
    q: Array
    A: sp.csc_matrix
    lower: Array
    upper: Array
    constant: float
    pairs: tuple[tuple[int, int], ...]
    own_rows: int
    max_acc: float

    def inputs(self, x: Array) -> Array:
        """The variables x (3MN,) as inputs (M, N, 3) [m/s^2], in the order of `drones`."""
        m, n = len(self.drones), self.horizon
        return np.ascontiguousarray(x.reshape(m, 3, n).transpose(0, 2, 1))

    def variables(self, u: Array) -> Array:
        """Inputs (M, N, 3) as the variables (3MN,)."""
        return np.ascontiguousarray(np.asarray(u, float).transpose(0, 2, 1)).ravel()

    def cost(self, u: Array) -> float:
        """Total prediction cost (sum of J) of inputs u (M, N, 3)."""
        x = self.variables(u)
        return float(0.5 * x @ (self.P @ x) + self.q @ x + self.constant)

    def violation(self, u: Array) -> float:
        """Largest violation [m] of the separation rows by inputs u (M, N, 3) (0 if none)."""
        rows = self.A.shape[0] - self.q.size
        ax = (self.A[:rows] @ self.variables(u)) if rows else np.zeros(0)
        return float(np.maximum(self.lower[:rows] - ax, 0.0).max(initial=0.0))


@dataclass(frozen=True)
class CentralisedResult:
    """The centralised solve.

    Attributes:
        u: Inputs (M, N, 3) [m/s^2], in the order of the QP's drones.
        cost: Total prediction cost (sum over drones of J).
        status: OSQP's status.
        iterations: OSQP iterations.
        setup_time: OSQP's setup (factorisation) in [s], wall time.
        solve_time: OSQP's solve in [s], wall time.
    """

    u: Array
    cost: float
    status: str
    iterations: int
    setup_time: float
    solve_time: float


def prediction_cost(config: PlannerConfig, p0: Array, v0: Array, r: Array, u: Array) -> float:
    """J(u) of inputs u (N, 3) [m/s^2] from p0 [m], v0 [m/s] towards r [m] (module docstring);
    a shorter u is padded with zeros, a longer one cut to the horizon N."""
    n = config.horizon
    u = np.asarray(u, float)[:n]
    if u.shape[0] < n:
        u = np.vstack([u, np.zeros((n - u.shape[0], 3))])
    Q, R, Q_N, (Px, Pu, Vx, Vu) = _objective(config)
    x0 = np.vstack([p0, v0])
    p = Px @ x0 + Pu @ u - np.asarray(r, float)[None]  # p(1..N) - r
    v = Vx @ x0 + Vu @ u
    stage = Q[0, 0] * np.sum(p[:-1] ** 2) + Q[1, 1] * np.sum(v[:-1] ** 2)
    end = np.stack([p[-1], v[-1]])  # (2, 3): per axis (position error, velocity)
    terminal = float(np.einsum("ia,ij,ja->", end, Q_N, end))
    return float(stage + R * np.sum(u**2) + terminal)


@functools.lru_cache(maxsize=16)
def _objective(config: PlannerConfig) -> tuple[Array, float, Array, tuple[Array, ...]]:
    """Q, R, Q_N and the rollout matrices (Px, Pu, Vx, Vu) of `config`, computed once."""
    model = model_for(config)
    Q, R = stage_weights(config)
    return Q, R, terminal_weight(model, Q, R), model.rollout_matrices(config.horizon)


@functools.lru_cache(maxsize=16)
def _prediction(config: PlannerConfig) -> PredictionQP:
    return build_prediction(config, 0)


def build_centralised(
    config: PlannerConfig,
    agents: Mapping[int, LinearisedAgent],
    include_own: bool = True,
) -> CentralisedQP:
    """The round's joined problem from the linearised agents (see the module docstring).

    Args:
        config: The planner settings the agents ran with.
        agents: The round's active agents, by drone, after `linearise`.
        include_own: Also the drones' own constraints (lost vehicles, planes, committed plans).
    """
    qp = _prediction(config)
    n = config.horizon
    drones = tuple(sorted(agents))
    slot = {i: d for d, i in enumerate(drones)}
    m = len(drones)
    nv = 3 * m * n
    P = sp.kron(sp.identity(3 * m, format="csc"), sp.csc_matrix(qp.H), format="csc")
    q = np.zeros(nv)
    constant = 0.0
    for d, i in enumerate(drones):
        a = agents[i]
        q[3 * d * n : 3 * (d + 1) * n] = _gradient(qp, a.p0, a.v0, a.r).T.ravel()
        constant += prediction_cost(config, a.p0, a.v0, a.r, np.zeros((n, 3)))
    pairs, etas, deltas = _pairs(agents)
    pr, pc = np.nonzero(qp.Pu)  # Pu is lower triangular: p(k + 1) depends on u(0..k)
    pv = qp.Pu[pr, pc]
    rows, cols, vals, lower = [], [], [], []
    offset = 0
    if pairs:
        eta = np.stack(etas)  # (Pairs, N, 3), from the lower-index drone's side
        delta = np.stack(deltas)
        ii = np.array([slot[i] for i, _ in pairs])
        jj = np.array([slot[j] for _, j in pairs])
        count = len(pairs)
        base = offset + n * np.arange(count)
        for axis in range(3):
            coef = eta[:, pr, axis] * pv[None]  # (Pairs, nnz)
            for side, sign in ((ii, 1.0), (jj, -1.0)):
                rows.append((base[:, None] + pr[None]).ravel())
                cols.append(((3 * side + axis)[:, None] * n + pc[None]).ravel())
                vals.append((sign * coef).ravel())
        free = _free_positions(qp, agents, drones)  # (M, N, 3): p(1..N) with u = 0
        rel = free[ii] - free[jj]
        lower.append((delta - np.sum(eta * rel, axis=-1)).ravel())
        offset += count * n
    own_rows = 0
    if include_own:
        for d, i in enumerate(drones):
            fixed = agents[i].fixed
            if not fixed.eta.shape[0]:
                continue
            free = _free_positions(qp, agents, (i,))[0]
            for c in range(fixed.eta.shape[0]):
                e = fixed.eta[c]
                for axis in range(3):
                    rows.append(offset + pr)
                    cols.append((3 * d + axis) * n + pc)
                    vals.append(e[pr, axis] * pv)
                lower.append(fixed.delta[c] - np.sum(e * (free - fixed.o[c]), axis=-1))
                offset += n
                own_rows += n
    # The input box, one identity row per variable.
    rows.append(offset + np.arange(nv))
    cols.append(np.arange(nv))
    vals.append(np.ones(nv))
    A = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(offset + nv, nv),
    )
    separation_lower = np.concatenate(lower) if lower else np.zeros(0)
    return CentralisedQP(
        drones=drones,
        horizon=n,
        P=P,
        q=q,
        A=A,
        lower=np.concatenate([separation_lower, -config.max_acc * np.ones(nv)]),
        upper=np.concatenate([np.full(offset, np.inf), config.max_acc * np.ones(nv)]),
        constant=constant,
        pairs=tuple(pairs),
        own_rows=own_rows,
        max_acc=config.max_acc,
    )


def solve_centralised(
    qp: CentralisedQP,
    eps: float = 1e-6,
    max_iter: int = 200_000,
    warm: Array | None = None,
) -> CentralisedResult:
    """Solve the joined QP with OSQP (polished), absolute and relative tolerance `eps`,
    optionally warm started from inputs `warm` (M, N, 3).

    Raises:
        SolverError: OSQP did not solve it (e.g. the linearised constraints are infeasible).
    """
    tick = time.perf_counter()
    solver = osqp.OSQP()
    solver.setup(
        sp.triu(qp.P, format="csc"), qp.q, qp.A, qp.lower, qp.upper, verbose=False,
        eps_abs=eps, eps_rel=eps, polishing=True, max_iter=max_iter,
    )
    if warm is not None:
        solver.warm_start(x=qp.variables(warm))
    setup = time.perf_counter() - tick
    tick = time.perf_counter()
    res = solver.solve(raise_error=False)
    solve = time.perf_counter() - tick
    ok = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
    if res.info.status_val not in ok or res.x is None or not np.all(np.isfinite(res.x)):
        raise SolverError("centralised", str(res.info.status))
    u = qp.inputs(np.asarray(res.x, float))
    return CentralisedResult(
        u=u,
        cost=qp.cost(u),
        status=str(res.info.status),
        iterations=int(res.info.iter),
        setup_time=setup,
        solve_time=solve,
    )


def _gradient(qp: PredictionQP, p0: Array, v0: Array, r: Array) -> Array:
    """g (N, 3) of the prediction QP with no copies (so 1/2 u'Hu + g'u = J(u) - J(0))."""
    return np.asarray(qp.Gx @ np.vstack([p0, v0]) + np.outer(qp.gr, r))


def _free_positions(
    qp: PredictionQP, agents: Mapping[int, LinearisedAgent], drones: Sequence[int]
) -> Array:
    """p(1..N) (len(drones), N, 3) [m] of each drone with zero inputs."""
    return np.stack([qp.Px @ np.vstack([agents[i].p0, agents[i].v0]) for i in drones])


def _pairs(
    agents: Mapping[int, LinearisedAgent],
) -> tuple[list[tuple[int, int]], list[Array], list[Array]]:
    """The coupled pairs (i < j) with eta and delta from i's side; a pair only the higher
    drone coupled (a lost message) is taken from its side, eta turned round."""
    found: dict[tuple[int, int], tuple[Array, Array]] = {}
    for i in sorted(agents):
        a = agents[i]
        for c, j in enumerate(a.coupled):
            if j not in agents:
                continue
            key = (min(i, j), max(i, j))
            if key in found:
                continue
            sign = 1.0 if i < j else -1.0
            found[key] = (sign * a.eta[c], a.delta[c])
    pairs = sorted(found)
    return pairs, [found[p][0] for p in pairs], [found[p][1] for p in pairs]
