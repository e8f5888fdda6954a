"""The distributed ADMM against a centralised solve, and its invariants."""

from __future__ import annotations

import dataclasses
import threading

import numpy as np
import pytest
from planner_problems import (
    CROSSING,
    HEAD_ON,
    committed_violations,
    request,
    sampled_min_distance,
    small_config,
)

from planner.agents.agent import Agent
from planner.agents.fleet import FleetPlanner
from planner.agents.runner import run_agent
from planner.baselines.centralised import build_centralised, solve_centralised
from planner.protocol.messages import Hello, Trajectory
from planner.protocol.plan import Obstacle, ReplanRequest
from planner.protocol.transport import InProcessTransport, LossyTransport


def centralised(cfg, agents: dict[int, Agent]) -> np.ndarray:
    """All drones' inputs u (M, N, 3) from one OSQP solve of the round's linearised problem
    (planner/baselines/centralised.py), solved tightly."""
    result = solve_centralised(build_centralised(cfg, agents), eps=1e-9)
    assert result.status == "solved"
    return result.u


@pytest.mark.parametrize("problem", [CROSSING, HEAD_ON])
def test_admm_converges_to_the_centralised_solution(problem) -> None:
    cfg = small_config(max_iterations=3000, tolerance=1e-7)
    req = request(*problem)
    fleet = FleetPlanner(cfg)
    result = fleet.plan(req)
    assert result.iterations < cfg.max_iterations  # stopped on residuals
    assert max(result.primal_residual, result.dual_residual) < 1e-7
    u_star = centralised(cfg, fleet.agents)
    for i, plan in enumerate(result.plans):
        assert plan is not None and plan.candidate == "full"
        # The ADMM's plan; what is flown is the same until the next replan, then brakes.
        np.testing.assert_allclose(fleet.agents[i].ahead.accelerations, u_star[i], atol=2e-4)
        k = cfg.steps_per_replan
        np.testing.assert_allclose(plan.accelerations[:k], u_star[i][:k], atol=2e-4)
    # The constraints are active: the problem is not the trivial one.
    assert any(agent.delta.size for agent in fleet.agents.values())


def test_both_agents_of_a_pair_use_one_constraint() -> None:
    cfg = small_config()
    fleet = FleetPlanner(cfg)
    fleet.plan(request(*HEAD_ON))
    a, b = fleet.agents[0], fleet.agents[1]
    np.testing.assert_allclose(a.eta, -b.eta)
    np.testing.assert_allclose(a.delta, b.delta)


def test_a_component_stops_at_one_iteration() -> None:
    # Two separate pairs that talk only within the pair.
    adj = np.zeros((4, 4), bool)
    adj[0, 1] = adj[1, 0] = adj[2, 3] = adj[3, 2] = True
    starts = [[-0.5, 0, 0], [0.5, 0, 0], [-1, 5, 0], [1, 5, 0]]
    goals = [[0.5, 0, 0], [-0.5, 0, 0], [-1, 5.2, 0], [1, 5.2, 0]]
    fleet = FleetPlanner(small_config(max_iterations=400))
    result = fleet.plan(request(starts, goals, adjacency=adj))
    its = [p.iterations for p in result.plans if p is not None]
    assert its[0] == its[1] and its[2] == its[3]
    assert its[0] != its[2]  # the easy pair stopped early


def test_an_iteration_budget_stops_the_round_early_and_safely() -> None:
    # A budget already spent: every agent stops after its first iteration, as at a cap of 1,
    # and what it flies is still certified against the others (checked on the motion).
    cfg = small_config(max_iterations=400)
    req = request(*HEAD_ON)
    unlimited = FleetPlanner(cfg).plan(req)
    assert unlimited.iterations > 1
    result = FleetPlanner(cfg).plan(dataclasses.replace(req, iteration_budget=0.0))
    flown = [p for p in result.plans if p is not None]
    assert [p.iterations for p in flown] == [1, 1]
    assert all(p.certified for p in flown)
    assert sampled_min_distance(flown, 0.0, 3 * cfg.horizon * cfg.dt) >= cfg.min_separation - 1e-6
    # A budget that is never reached changes nothing.
    ample = FleetPlanner(cfg).plan(dataclasses.replace(req, iteration_budget=60.0))
    assert ample.iterations == unlimited.iterations
    assert np.allclose(ample.plans[0].positions, unlimited.plans[0].positions)


def test_plans_are_certified_in_continuous_time() -> None:
    cfg = small_config()
    result = FleetPlanner(cfg).plan(request(*CROSSING))
    assert not result.fallbacks and not result.uncertified
    assert sampled_min_distance(result.plans, 0.0, 3.0) >= cfg.min_separation - 1e-6


@pytest.mark.parametrize("seed", range(6))
def test_lost_messages_never_give_an_unsafe_plan(seed: int) -> None:
    cfg = small_config()
    transport = LossyTransport(InProcessTransport(), loss=0.3, seed=seed)
    fleet = FleetPlanner(cfg, transport)
    result = fleet.plan(request(*HEAD_ON))
    assert transport.dropped > 0 and result.messages_lost == transport.dropped
    flown = [p for p in result.plans if p is not None]
    assert all(p.certified for p in flown)
    # what it flies as a new plan keeps its floor from the other's committed plan (at rest)
    starts = np.asarray(HEAD_ON[0])
    assert committed_violations([result], starts, cfg.min_separation) == []
    # Checked on the motion itself, sampled densely, over the plans and their braking to rest.
    assert sampled_min_distance(flown, 0.0, 3 * cfg.horizon * cfg.dt) >= cfg.min_separation - 1e-6


def test_close_start_separates_without_nan_or_unbounded_duals() -> None:
    cfg = small_config(min_separation=0.5, max_iterations=200)
    req = request([[0, 0, 0], [0.2, 0.4, 0]], [[0.2, 0.4, 0], [0, 0, 0]])
    fleet = FleetPlanner(cfg)
    result = fleet.plan(req)
    for agent in fleet.agents.values():
        assert np.isfinite(agent.lam).all() and np.abs(agent.lam).max() < 1e3
    plans = [p for p in result.plans if p is not None]
    d = np.linalg.norm(plans[0].positions - plans[1].positions, axis=1)
    assert np.isfinite(d).all()
    assert d[-1] > d[0]  # they move apart


def test_threaded_agents_over_a_transport_match_lockstep() -> None:
    cfg = small_config()
    req = request(*CROSSING)
    lockstep = FleetPlanner(cfg).plan(req)
    transport = InProcessTransport()
    agents = {i: Agent(i, cfg) for i in range(req.size)}
    plans: dict[int, object] = {}

    def fly(i: int) -> None:
        plans[i] = run_agent(agents[i], req, transport, budget=20.0)

    threads = [threading.Thread(target=fly, args=(i,)) for i in agents]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=30)
    assert not any(t.is_alive() for t in threads)
    for i in agents:
        np.testing.assert_allclose(plans[i].accelerations, lockstep.plans[i].accelerations)


class DropHellos(InProcessTransport):
    """The link is down exactly at the start of a round."""

    def send(self, msg, receivers) -> None:
        if not isinstance(msg, Hello):
            super().send(msg, receivers)


def test_a_lost_hello_is_rebuilt_from_the_request() -> None:
    cfg = small_config()
    req = request([[0, 0, 0], [1.0, 0.02, 0]], [[1.0, 0, 0], [0, 0, 0]])
    result = FleetPlanner(cfg, DropHellos()).plan(req)
    # Everything a Hello says is in the request: the round goes on as if it had arrived.
    clean = FleetPlanner(cfg).plan(req)
    for got, want in zip(result.plans, clean.plans):
        assert got is not None and want is not None and got.candidate == want.candidate
        np.testing.assert_allclose(got.accelerations, want.accelerations, atol=1e-9)
    assert sampled_min_distance(result.plans, 0.0, 3.0) >= cfg.min_separation - 1e-6


def test_the_stop_spreads_when_a_message_is_lost() -> None:
    """Drop one trajectory message: agents may stop an iteration apart, never later."""

    class DropOne(InProcessTransport):
        dropped = False

        def send(self, msg, receivers) -> None:
            if isinstance(msg, Trajectory) and msg.sender == 0 and msg.iteration == 1:
                receivers = [r for r in receivers if r != 1]
            super().send(msg, receivers)

    adj = np.zeros((3, 3), bool)
    adj[0, 1] = adj[1, 0] = adj[1, 2] = adj[2, 1] = True
    req = request([[0, 0, 0], [1, 0, 0], [2, 0, 0]], [[0, 1, 0], [1, 1, 0], [2, 1, 0]],
                  adjacency=adj)
    result = FleetPlanner(small_config(tolerance=1e-2), DropOne()).plan(req)
    its = [p.iterations for p in result.plans if p is not None]
    assert max(its) - min(its) <= 2


def test_flown_plans_are_stopping_plans() -> None:
    cfg = small_config(horizon=30, replan_period=1.0)
    fleet = FleetPlanner(cfg)
    plan = fleet.plan(request([[0, 0, 0]], [[5, 0, 0]])).plans[0]
    ahead = fleet.agents[0].ahead
    assert plan is not None and np.abs(ahead.velocities[-1]).max() > 0.1
    k = cfg.steps_per_replan
    np.testing.assert_array_equal(plan.accelerations[:k], ahead.accelerations[:k])
    np.testing.assert_allclose(plan.velocities[-1], 0.0, atol=1e-12)  # at rest by the end


def test_shifted_plans_brake_instead_of_stopping_dead() -> None:
    cfg = small_config()
    fleet = FleetPlanner(cfg)
    fleet.plan(request([[0, 0, 0]], [[5, 0, 0]]))
    plan = fleet.agents[0].ahead
    assert np.abs(plan.velocities[-1]).max() > 0.1
    tail = plan.shifted(plan.t0 + 6 * cfg.dt, cfg.max_acc)
    # Flyable: every step follows the exact zero-order-hold dynamics.
    p, v, a, dt = tail.positions, tail.velocities, tail.accelerations, cfg.dt
    np.testing.assert_allclose(p[1:], p[:-1] + v[:-1] * dt + 0.5 * a * dt * dt, atol=1e-12)
    np.testing.assert_allclose(v[1:], v[:-1] + a * dt, atol=1e-12)
    assert np.abs(a).max() <= cfg.max_acc + 1e-12


def _lost_vehicle_ahead(velocity: list[float]) -> tuple:
    """One drone at rest bound 3 m along x, a lost vehicle 0.8 m ahead of it moving at
    `velocity` [m/s]: the fleet plan, and the smallest distance [m] of the drone's plan from
    the vehicle over the horizon, sampled at 1 kHz."""
    cfg = small_config()
    n, dt = cfg.horizon, cfg.dt
    lost = Obstacle.constant_velocity(np.array([0.8, 0.0, 1.0]), np.array(velocity), n, dt,
                                      coast=n * dt)
    req = ReplanRequest(0, 0.0, np.array([[0.0, 0.0, 1.0]]), np.zeros((1, 3)),
                        np.array([[3.0, 0.0, 1.0]]), np.zeros((1, 1), bool), obstacles=(lost,))
    result = FleetPlanner(cfg).plan(req)
    plan = result.plans[0]
    ts = np.linspace(0.0, n * dt, 1001)
    where = np.stack([np.interp(ts, np.arange(n + 1) * dt, lost.positions[:, a])
                      for a in range(3)], axis=1)
    gap = min(float(np.linalg.norm(plan.sample(t)[0] - w)) for t, w in zip(ts, where))
    return cfg, result, gap


def test_the_certified_flag_is_false_when_no_candidate_keeps_off_a_lost_vehicle() -> None:
    """`certified` and `uncertified` are live: without a lost vehicle the tail's margin is
    +inf (only lost vehicles can make every candidate fail), so a flight without one cannot
    show them false. A lost vehicle at rest ahead is planned around and certified; one that
    comes at the drone at 1 m/s from 0.8 m leaves no candidate its floor: the plan is
    flown, marked uncertified and counted, and does come within min_separation of it."""
    cfg, result, gap = _lost_vehicle_ahead([0.0, 0.0, 0.0])
    assert result.plans[0].certified and result.uncertified == ()
    assert gap >= cfg.min_separation - 1e-6
    cfg, result, gap = _lost_vehicle_ahead([-1.0, 0.0, 0.0])
    assert not result.plans[0].certified and result.uncertified == (0,)
    assert gap < cfg.min_separation
