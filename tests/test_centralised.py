"""The centralised baseline (planner/baselines/centralised.py): the built QP is the agents' round,
term for term; its optimum is checked against the ADMM in tests/test_admm.py."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from planner_problems import request, small_config

from planner.admm.model import model_for
from planner.admm.prediction import build_prediction
from planner.agents.fleet import FleetPlanner
from planner.baselines.centralised import build_centralised, solve_centralised
from planner.baselines.cost import prediction_cost
from planner.protocol.plan import Obstacle

# Three drones crossing near one point, with an obstacle in the way of one of them.
STARTS = [[-1.0, 0.0, 1.0], [1.0, 0.1, 1.0], [0.0, -1.0, 1.2]]
GOALS = [[1.0, 0.0, 1.0], [-1.0, 0.1, 1.0], [0.0, 1.0, 1.0]]


@pytest.fixture(scope="module")
def round_():
    # Iterated to convergence, so that the ADMM's plans solve the round's problem.
    cfg = small_config(max_iterations=3000, tolerance=1e-6)
    req = request(STARTS, GOALS, velocities=[[0.3, 0, 0], [-0.2, 0, 0], [0, 0.2, 0]])
    obstacle = Obstacle.constant_velocity([0.0, 0.5, 1.1], [0.0, 0.0, 0.0], cfg.horizon, cfg.dt)
    req = dataclasses.replace(req, obstacles=(obstacle,))
    fleet = FleetPlanner(cfg)
    fleet.plan(req)
    return cfg, fleet.agents


def _positions(cfg, agent, u: np.ndarray) -> np.ndarray:
    p, _ = model_for(cfg).simulate(agent.p0, agent.v0, u)
    return p[1:]


def test_rows_are_the_agents_constraints(round_) -> None:
    cfg, agents = round_
    qp = build_centralised(cfg, agents)
    n = cfg.horizon
    assert qp.pairs and qp.own_rows  # the problem is not the trivial one
    rng = np.random.default_rng(0)
    u = rng.uniform(-cfg.max_acc, cfg.max_acc, (3, n, 3))
    slack = qp.A @ qp.variables(u) - qp.lower
    p = {i: _positions(cfg, agents[i], u[d]) for d, i in enumerate(qp.drones)}
    for b, (i, j) in enumerate(qp.pairs):
        c = agents[i].coupled.index(j)
        want = np.sum(agents[i].eta[c] * (p[i] - p[j]), axis=1) - agents[i].delta[c]
        np.testing.assert_allclose(slack[b * n : (b + 1) * n], want, atol=1e-9)
    row = len(qp.pairs) * n
    for i in qp.drones:
        fixed = agents[i].fixed
        for c in range(fixed.eta.shape[0]):
            want = np.sum(fixed.eta[c] * (p[i] - fixed.o[c]), axis=1) - fixed.delta[c]
            np.testing.assert_allclose(slack[row : row + n], want, atol=1e-9)
            row += n
    assert row == len(qp.pairs) * n + qp.own_rows == qp.separation_rows
    # The dynamics hold exactly for rolled-out states (equality rows), then the box: one row
    # per input.
    dynamics = 2 * n * 3 * len(qp.drones)
    np.testing.assert_allclose(slack[row : row + dynamics], 0.0, atol=1e-12)
    np.testing.assert_array_equal(qp.lower[row : row + dynamics], qp.upper[row : row + dynamics])
    inputs = 3 * n * len(qp.drones)
    box = slice(row + dynamics, row + dynamics + inputs)
    np.testing.assert_allclose(slack[box] - cfg.max_acc, u.transpose(0, 2, 1).ravel(), atol=1e-12)
    assert np.all(qp.upper[box] == cfg.max_acc) and np.all(np.isinf(qp.upper[:row]))
    # then the prediction's own rows (planner/admm/area_rows.py): upper bounds only
    area = slice(row + dynamics + inputs, None)
    assert np.all(np.isinf(qp.lower[area]))
    count = sum(0 if agents[i].area is None else agents[i].area.count for i in qp.drones)
    assert qp.A[area].shape[0] == count  # (none here: no row of theirs is within reach)
    np.testing.assert_allclose(qp.inputs(qp.variables(u)), u)


def test_cost_is_the_prediction_objective(round_) -> None:
    cfg, agents = round_
    qp = build_centralised(cfg, agents)
    pred = build_prediction(cfg, 0)
    rng = np.random.default_rng(1)
    u = rng.uniform(-1, 1, (3, cfg.horizon, 3))
    costs = [prediction_cost(cfg, agents[i].p0, agents[i].v0, agents[i].r, u[d])
             for d, i in enumerate(qp.drones)]
    assert qp.cost(u) == pytest.approx(sum(costs), rel=1e-10)
    a = agents[0]
    g = pred.Gx @ np.vstack([a.p0, a.v0]) + np.outer(pred.gr, a.r)
    quadratic = sum(0.5 * u[0][:, k] @ pred.H @ u[0][:, k] + g[:, k] @ u[0][:, k]
                    for k in range(3))
    zero = prediction_cost(cfg, a.p0, a.v0, a.r, np.zeros_like(u[0]))
    assert costs[0] - zero == pytest.approx(quadratic, rel=1e-10)


def test_the_optimum_is_feasible_and_no_worse_than_the_admm(round_) -> None:
    cfg, agents = round_
    qp = build_centralised(cfg, agents)
    result = solve_centralised(qp, eps=1e-8)
    assert qp.violation(result.u) < 1e-6
    admm = np.stack([agents[i].pred.u for i in qp.drones])
    assert qp.violation(admm) < 1e-4
    assert result.cost <= qp.cost(admm) + 1e-6 * abs(result.cost)
    assert qp.cost(admm) == pytest.approx(result.cost, rel=1e-4)
    assert result.setup_time >= 0 and result.solve_time >= 0 and result.iterations > 0
