"""The double integrator and its Riccati terminal weight (seed eq. 3, 4, 6)."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from planner.admm.model import DoubleIntegrator, stage_weights, terminal_weight
from planner.config import PlannerConfig


def test_zoh_matches_the_continuous_double_integrator() -> None:
    dt = 0.1
    Ac = np.array([[0.0, 1.0], [0.0, 0.0]])
    Bc = np.array([[0.0], [1.0]])
    # Van Loan: exp([[Ac, Bc], [0, 0]] dt) holds the exact discretisation.
    M = scipy.linalg.expm(np.block([[Ac, Bc], [np.zeros((1, 3))]]) * dt)
    model = DoubleIntegrator(dt, exact=True)
    np.testing.assert_allclose(model.A, M[:2, :2], atol=1e-12)
    np.testing.assert_allclose(model.B, M[:2, 2:], atol=1e-12)


def test_euler_is_the_seeds_model() -> None:
    model = DoubleIntegrator(0.1, exact=False)
    np.testing.assert_allclose(model.B, [[0.0], [0.1]])


def test_rollout_matrices_agree_with_stepping() -> None:
    rng = np.random.default_rng(3)
    for exact in (True, False):
        model = DoubleIntegrator(0.2, exact=exact)
        u = rng.normal(size=(7, 3))
        p0, v0 = rng.normal(size=3), rng.normal(size=3)
        p, v = model.simulate(p0, v0, u)
        x = np.vstack([p0, v0])
        for k in range(7):
            x = model.A @ x + model.B @ u[k : k + 1]
            np.testing.assert_allclose(x[0], p[k + 1], atol=1e-12)
            np.testing.assert_allclose(x[1], v[k + 1], atol=1e-12)


def test_terminal_weight_solves_the_riccati_equation() -> None:
    cfg = PlannerConfig()
    model = DoubleIntegrator(cfg.dt)
    Q, R = stage_weights(cfg)
    P = terminal_weight(model, Q, R)
    A, B = model.A, model.B
    rhs = A.T @ P @ A - A.T @ P @ B @ np.linalg.inv(B.T @ P @ B + R) @ B.T @ P @ A + Q
    np.testing.assert_allclose(P, rhs, rtol=1e-9)
    assert np.all(np.linalg.eigvalsh(P) > 0)
