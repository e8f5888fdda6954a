"""A centralised solve of one round's linearised problem: the baseline the ADMM is judged by.

After `Agent.linearise`, a round's ADMM solves one convex problem: every drone's prediction QP
(planner/admm/prediction.py, without the ADMM's lambda and rho terms, i.e. with no copies) joined,
subject to each drone's input box, the coupled pairs' linearised constraints

    eta_ij(k)' (p_i(k) - p_j(k)) >= delta_ij(k),   k = 1..N

and each drone's own constraints (planner/safety/constraints.py: lost vehicles, committed plans it
plans around, separating planes, and static obstacles, planner/admm/obstacles.py)
eta(k)' (p_i(k) - o(k)) >= delta(k), and the flight area's rows of its prediction
(planner/admm/area_rows.py: floor, ceiling, fence, speed limits, braking tails, corridor)
n_p' p_i(k) + n_v' v_i(k) <= b(k), so that the side-by-side is fair. `build_centralised`
writes that problem as one sparse QP from the agents' own data (so it is exactly the round they
solved), and `solve_centralised` solves it with OSQP.

The QP keeps the states as variables, with the dynamics x(k+1) = A x(k) + B u(k) as equality
rows (the prediction QP eliminates them instead): each separation row then reads two drones'
positions at one step (6 entries, not the 6k of the condensed form), and the KKT matrix OSQP
factorises stays sparse however many pairs are coupled. The optimum is the same.

The cost is planner/baselines/cost.py's `prediction_cost`, summed over the drones.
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

from planner.admm.area_rows import AreaRows
from planner.admm.model import DoubleIntegrator, model_for, round_config
from planner.baselines.cost import objective
from planner.config import PlannerConfig
from planner.exceptions import SolverError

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
    @property
    def area(self) -> AreaRows | None: ...


class _Fixed(Protocol):
    @property
    def eta(self) -> Array: ...
    @property
    def o(self) -> Array: ...
    @property
    def delta(self) -> Array: ...


@dataclass(frozen=True)
class CentralisedQP:
    """min 1/2 z'Pz + q'z s.t. lower <= A z <= upper, over every drone's inputs and states.

    Attributes:
        drones: The drones, in the order of the variables.
        horizon: N.
        P: Hessian, sparse (9MN, 9MN).
        q: Gradient (9MN,).
        A: Constraint matrix; rows: pair constraints (N per pair), own constraints (N each),
            dynamics (2N per drone and axis, equalities), the input box (N per drone and axis),
            then the flight area's rows (upper bounds only).
        lower, upper: Its bounds (upper is inf on the separation rows).
        constant: So that 1/2 z'Pz + q'z + constant is the total cost, the sum of J.
        pairs: The coupled pairs (i, j), i < j, in the order of their rows.
        own_rows: Rows of the drones' own constraints.
        initial: Each drone's state now, (M, 2, 3): p0 [m] and v0 [m/s].
        max_acc: The input box bound [m/s^2].
        dt: The step [s]; exact: the zero-order-hold model (else the seed's Euler model).

    Variables of drone drones[d] and axis a (0 x, 1 y, 2 z) start at b = 3 N (3 d + a):
    u(0..N-1) at b + k, p(1..N) at b + N + k, v(1..N) at b + 2 N + k.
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
    initial: Array
    max_acc: float
    dt: float
    exact: bool

    @property
    def separation_rows(self) -> int:
        """Rows of pair and own constraints (the first rows of A)."""
        return len(self.pairs) * self.horizon + self.own_rows

    def inputs(self, z: Array) -> Array:
        """The inputs (M, N, 3) [m/s^2] in the variables z, in the order of `drones`."""
        m, n = len(self.drones), self.horizon
        return np.ascontiguousarray(z.reshape(m, 3, 3, n)[:, :, 0, :].transpose(0, 2, 1))

    def variables(self, u: Array) -> Array:
        """The variables z of inputs u (M, N, 3), states rolled out from `initial`."""
        m, n = len(self.drones), self.horizon
        u = np.asarray(u, float)
        model = _model(self.dt, self.exact)
        z = np.empty((m, 3, 3, n))
        for d in range(m):
            p, v = model.simulate(self.initial[d, 0], self.initial[d, 1], u[d])
            z[d, :, 0], z[d, :, 1], z[d, :, 2] = u[d].T, p[1:].T, v[1:].T
        return z.ravel()

    def cost(self, u: Array) -> float:
        """Total prediction cost (sum of J) of inputs u (M, N, 3)."""
        z = self.variables(u)
        return float(0.5 * z @ (self.P @ z) + self.q @ z + self.constant)

    def violation(self, u: Array) -> float:
        """Largest violation [m] of the separation rows by inputs u (M, N, 3) (0 if none)."""
        rows = self.separation_rows
        if not rows:
            return 0.0
        az = self.A[:rows] @ self.variables(u)
        return float(np.maximum(self.lower[:rows] - az, 0.0).max())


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


@functools.lru_cache(maxsize=16)
def _model(dt: float, exact: bool) -> DoubleIntegrator:
    return DoubleIntegrator(dt, exact=exact)


@functools.lru_cache(maxsize=16)
def _block(config: PlannerConfig) -> tuple[sp.csc_matrix, Array, Array, sp.csc_matrix]:
    """One drone-axis block of 3N variables (u, p, v): its Hessian, its gradient per unit
    reference, its constant per unit reference squared, and its dynamics rows (2N, 3N), whose
    right-hand side is `_dynamics_rhs`."""
    n = config.horizon
    Q, R, Q_N, _ = objective(config)
    diag = np.concatenate([
        np.full(n, 2.0 * R),
        np.r_[np.full(n - 1, 2.0 * Q[0, 0]), 2.0 * Q_N[0, 0]],
        np.r_[np.full(n - 1, 2.0 * Q[1, 1]), 2.0 * Q_N[1, 1]],
    ])
    hessian = sp.diags(diag).tolil()
    hessian[2 * n - 1, 3 * n - 1] = hessian[3 * n - 1, 2 * n - 1] = 2.0 * Q_N[0, 1]
    # Linear and constant terms of (p - r)' Q (p - r) with the goal velocity zero.
    per_r = np.zeros(3 * n)
    per_r[n : 2 * n - 1] = -2.0 * Q[0, 0]
    per_r[2 * n - 1] = -2.0 * Q_N[0, 0]
    per_r[3 * n - 1] = -2.0 * Q_N[0, 1]
    per_r2 = np.array([(n - 1) * Q[0, 0] + Q_N[0, 0]])
    # x(k+1) - A x(k) - B u(k) = 0 for k = 0..N-1; x(0) moves to the right-hand side.
    model = model_for(config)
    a, b = model.A, model.B[:, 0]
    dyn = sp.lil_matrix((2 * n, 3 * n))
    for k in range(n):
        for row, (state, start) in enumerate(((0, n), (1, 2 * n))):
            dyn[2 * k + row, start + k] = 1.0
            dyn[2 * k + row, k] = -b[state]
            if k > 0:
                dyn[2 * k + row, n + k - 1] = -a[state, 0]
                dyn[2 * k + row, 2 * n + k - 1] = -a[state, 1]
    return sp.csc_matrix(hessian), per_r, per_r2, sp.csc_matrix(dyn)


def _dynamics_rhs(config: PlannerConfig, p0: float, v0: float) -> Array:
    """Right-hand side (2N,) of one block's dynamics rows: A x(0) in the first step's rows."""
    a = model_for(config).A
    rhs = np.zeros(2 * config.horizon)
    rhs[0] = a[0, 0] * p0 + a[0, 1] * v0
    rhs[1] = a[1, 0] * p0 + a[1, 1] * v0
    return rhs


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
    n = config.horizon
    drones = tuple(sorted(agents))
    slot = {i: d for d, i in enumerate(drones)}
    m = len(drones)
    blocks = 3 * m
    width = 3 * n
    nv = blocks * width
    r = np.stack([np.asarray(agents[i].r, float) for i in drones])  # (M, 3)
    initial = np.stack([np.vstack([agents[i].p0, agents[i].v0]) for i in drones]).astype(float)
    # Each drone's block with its round's weights (stiffer near its target, as its agent's).
    parts = [_block(round_config(config, agents[i].p0, agents[i].v0, agents[i].r)) for i in drones]
    dyn = _block(config)[3]  # the dynamics rows do not depend on the weights
    P = sp.block_diag([part[0] for part in parts for _ in range(3)], format="csc") \
        if parts else sp.csc_matrix((0, 0))
    q = np.concatenate([r[d, a] * parts[d][1] for d in range(m) for a in range(3)])
    constant = float(sum(parts[d][2][0] * np.sum(r[d] ** 2) for d in range(m)))

    def position(d: int, axis: int) -> int:
        """Column of p(1) of drone slot d, axis; p(k + 1) is k further."""
        return (3 * d + axis) * width + n

    rows, cols, vals, lower = [], [], [], []
    pairs, etas, deltas = _pairs(agents)
    steps = np.arange(n)
    if pairs:
        eta = np.stack(etas)  # (Pairs, N, 3), from the lower-index drone's side
        count = len(pairs)
        row = (np.arange(count)[:, None] * n + steps[None]).ravel()  # pair-major, then k
        for axis in range(3):
            for drone_slots, sign in (([slot[i] for i, _ in pairs], 1.0),
                                      ([slot[j] for _, j in pairs], -1.0)):
                start = np.array([position(d, axis) for d in drone_slots])
                rows.append(row)
                cols.append((start[:, None] + steps[None]).ravel())
                vals.append(sign * eta[:, :, axis].ravel())
        lower.append(np.stack(deltas).ravel())
    offset = len(pairs) * n
    own_rows = 0
    if include_own:
        for d, i in enumerate(drones):
            fixed = agents[i].fixed
            for c in range(fixed.eta.shape[0]):
                for axis in range(3):
                    rows.append(offset + steps)
                    cols.append(position(d, axis) + steps)
                    vals.append(fixed.eta[c][:, axis])
                lower.append(fixed.delta[c] + np.sum(fixed.eta[c] * fixed.o[c], axis=-1))
                offset += n
                own_rows += n
    separation = offset
    # Dynamics of every block, equalities.
    dyn_coo = dyn.tocoo()
    for block in range(blocks):
        rows.append(offset + dyn_coo.row)
        cols.append(block * width + dyn_coo.col)
        vals.append(dyn_coo.data)
        offset += 2 * n
    rhs = np.concatenate([
        _dynamics_rhs(config, initial[d, 0, axis], initial[d, 1, axis])
        for d in range(m) for axis in range(3)
    ])
    # The input box: one row per input.
    u_cols = (np.arange(blocks)[:, None] * width + steps[None]).ravel()
    rows.append(offset + np.arange(u_cols.size))
    cols.append(u_cols)
    vals.append(np.ones(u_cols.size))
    offset += u_cols.size
    area_upper = []
    for d, i in enumerate(drones):
        area = agents[i].area
        if area is None:
            continue
        for f, k in zip(*np.nonzero(np.isfinite(area.bound))):
            for axis in range(3):
                base = (3 * d + axis) * width
                for col, coef in ((base + n + k, area.n_p[f, k, axis]),
                                  (base + 2 * n + k, area.n_v[f, k, axis])):
                    if coef != 0.0:
                        rows.append(np.array([offset]))
                        cols.append(np.array([col]))
                        vals.append(np.array([coef]))
            area_upper.append(area.bound[f, k])
            offset += 1
    A = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(offset, nv)
    )
    box = config.max_acc * np.ones(u_cols.size)
    separation_lower = np.concatenate(lower) if lower else np.zeros(0)
    return CentralisedQP(
        drones=drones,
        horizon=n,
        P=P,
        q=q,
        A=A,
        lower=np.concatenate([separation_lower, rhs, -box, np.full(len(area_upper), -np.inf)]),
        upper=np.concatenate([np.full(separation, np.inf), rhs, box, np.asarray(area_upper)]),
        constant=constant,
        pairs=tuple(pairs),
        own_rows=own_rows,
        initial=initial,
        max_acc=config.max_acc,
        dt=config.dt,
        exact=config.model == "zoh",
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
