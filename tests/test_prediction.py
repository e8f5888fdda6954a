"""The prediction QP (seed eq. 9, section 4.1) against the seed's own state-space form."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.sparse as sp
from planner_problems import small_config

from planner.admm.model import model_for, stage_weights, terminal_weight
from planner.admm.prediction import build_prediction, solve_prediction
from planner.config import PlannerConfig


def seed_form_solution(
    cfg: PlannerConfig, n_copies: int, p0: np.ndarray, v0: np.ndarray, r: np.ndarray,
    copies: np.ndarray, lams: np.ndarray,
) -> np.ndarray:
    """Solve one axis at a time in the seed's variables s = [x(0..N), u(0..N-1)] with OSQP.

    copies, lams: (n_copies, N, 3) copies c(1..N) and their duals.
    """
    n = cfg.horizon
    model = model_for(cfg)
    Q, R = stage_weights(cfg)
    Q_N = terminal_weight(model, Q, R)
    rho = cfg.rho
    nx = 2 * (n + 1)
    out = np.zeros((n, 3))
    for axis in range(3):
        P = np.zeros((nx + n, nx + n))
        q = np.zeros(nx + n)
        ref = np.array([r[axis], 0.0])
        for k in range(n + 1):
            W = Q_N if k == n else Q
            sl = slice(2 * k, 2 * k + 2)
            P[sl, sl] += 2 * W
            q[sl] += -2 * W @ ref
            if k >= 1:
                P[2 * k, 2 * k] += rho * n_copies
                q[2 * k] += np.sum(lams[:, k - 1, axis] - rho * copies[:, k - 1, axis])
        P[nx:, nx:] += 2 * R * np.eye(n)
        # Equalities: x(0) = x0, x(k+1) - A x(k) - B u(k) = 0; box on u only.
        rows = []
        Aeq = np.zeros((nx, nx + n))
        beq = np.zeros(nx)
        Aeq[0:2, 0:2] = np.eye(2)
        beq[0:2] = [p0[axis], v0[axis]]
        for k in range(n):
            Aeq[2 * k + 2 : 2 * k + 4, 2 * k + 2 : 2 * k + 4] = np.eye(2)
            Aeq[2 * k + 2 : 2 * k + 4, 2 * k : 2 * k + 2] = -model.A
            Aeq[2 * k + 2 : 2 * k + 4, nx + k] = -model.B[:, 0]
        rows.append(Aeq)
        Abox = np.hstack([np.zeros((n, nx)), np.eye(n)])
        A = np.vstack([Aeq, Abox])
        lo = np.concatenate([beq, -cfg.max_acc * np.ones(n)])
        hi = np.concatenate([beq, cfg.max_acc * np.ones(n)])
        solver = osqp.OSQP()
        solver.setup(
            sp.triu(sp.csc_matrix(P), format="csc"), q, sp.csc_matrix(A), lo, hi,
            verbose=False, eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=100000,
        )
        res = solver.solve(raise_error=False)
        assert res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        out[:, axis] = res.x[nx:]
    return out


@pytest.mark.parametrize("model", ["zoh", "euler"])
@pytest.mark.parametrize("scale", [0.05, 3.0])  # box inactive / active
def test_condensed_qp_matches_the_seed_form(model: str, scale: float) -> None:
    cfg = small_config(model=model)
    rng = np.random.default_rng(7)
    n_copies = 3
    copies = rng.normal(size=(n_copies, cfg.horizon, 3)) * scale
    lams = rng.normal(size=(n_copies, cfg.horizon, 3)) * scale * 10
    p0, v0 = rng.normal(size=3) * scale, rng.normal(size=3) * 0.2 * scale
    r = rng.normal(size=3) * scale
    qp = build_prediction(cfg, n_copies)
    S = (lams - cfg.rho * copies).sum(axis=0)
    res = solve_prediction(qp, p0, v0, r, S)
    ref = seed_form_solution(cfg, n_copies, p0, v0, r, copies, lams)
    np.testing.assert_allclose(res.u, ref, atol=1e-5)
    assert np.abs(res.u).max() <= cfg.max_acc
    assert res.box_active == (scale > 1)


def test_initial_trajectory_goes_to_the_goal_at_rest() -> None:
    cfg = PlannerConfig()
    qp = build_prediction(cfg, 0)
    res = solve_prediction(qp, np.zeros(3), np.zeros(3), np.array([0.5, -0.3, 0.2]))
    np.testing.assert_allclose(res.positions[0], 0.0)
    # Three seconds of horizon bring it most of the way, slowing down.
    goal = np.array([0.5, -0.3, 0.2])
    assert np.linalg.norm(res.positions[-1] - goal) < 0.2 * np.linalg.norm(goal)
    assert np.linalg.norm(res.velocities[-1]) < 0.15
    assert not res.box_active


def test_far_goal_saturates_the_box_exactly() -> None:
    cfg = PlannerConfig()
    qp = build_prediction(cfg, 0)
    res = solve_prediction(qp, np.zeros(3), np.zeros(3), np.array([50.0, 0.0, 0.0]))
    assert res.box_active
    assert res.u[0, 0] == pytest.approx(cfg.max_acc)
    assert np.abs(res.u).max() <= cfg.max_acc


def test_predictions_solved_in_one_batch_match_one_by_one() -> None:
    """solve_predictions batches the box-constrained axes of several agents (with different
    numbers of copies); each gets what it gets alone, box active or not."""
    from planner.admm.prediction import PredictionCall, solve_predictions

    cfg = small_config()
    rng = np.random.default_rng(5)
    calls = []
    for n_copies, far in [(0, 0.1), (1, 3.0), (3, 3.0), (1, 0.1)]:
        qp = build_prediction(cfg, n_copies)
        S = None if n_copies == 0 else rng.normal(scale=far, size=(cfg.horizon, 3))
        calls.append(PredictionCall(qp, np.zeros(3), np.zeros(3),
                                    rng.normal(scale=far, size=3), S))
    together = solve_predictions(calls)
    assert any(r.box_active for r in together) and not all(r.box_active for r in together)
    for call, res in zip(calls, together):
        alone = solve_prediction(call.qp, call.p0, call.v0, call.r, call.S)
        np.testing.assert_allclose(res.u, alone.u, atol=1e-9)
        np.testing.assert_allclose(res.positions, alone.positions, atol=1e-9)
