"""The round deadline: an agent finishes its round by the deadline whatever arrives."""

from __future__ import annotations

import numpy as np

from planner.agents.agent import Agent
from planner.agents.fleet import FleetPlanner
from planner.agents.runner import FINISH_SHARE, RoundStats, run_round
from planner.config import PlannerConfig
from planner.protocol.plan import ReplanRequest
from planner.protocol.transport import InProcessTransport


class FakeTime:
    """A clock that moves only when a receive waits out its timeout (nothing ever arrives
    from the silent neighbour)."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


class WaitsOnClock(InProcessTransport):
    """Receives never block; a receive that misses a sender advances the fake clock by its
    whole timeout, as a real wait for a silent neighbour would."""

    def __init__(self, clock: FakeTime) -> None:
        super().__init__()
        self.clock = clock
        self.timeouts: list[float] = []

    def receive(self, receiver, key, senders, timeout):
        wanted = list(senders)
        got = super().receive(receiver, key, wanted, 0.0)
        if len(got) < len(wanted) and timeout > 0:  # not a peek
            self.timeouts.append(timeout)
            self.clock.now += timeout
        return got


def two_drones(config: PlannerConfig) -> ReplanRequest:
    return ReplanRequest(
        round_id=0, t0=0.0,
        positions=np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]]),
        velocities=np.zeros((2, 3)),
        references=np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]]),
        adjacency=np.array([[False, True], [True, False]]),
    )


def test_a_silent_neighbour_costs_the_deadline_and_no_more() -> None:
    cfg = PlannerConfig(horizon=10, dt=0.1, replan_period=0.5, max_iterations=45)
    clock = FakeTime()
    transport = WaitsOnClock(clock)
    stats = RoundStats()
    budget = 0.8
    start = clock.now
    plans = run_round({0: Agent(0, cfg)}, two_drones(cfg), transport, start + budget, clock,
                      stats)
    assert set(plans) == {0}
    assert clock.now - start <= budget + 1e-9  # every wait fitted in the round's time
    assert stats.cut and stats.missing > 0
    # it stopped iterating once the iterating time was over (the Finals' share kept)
    waits_in_iterations = sum(transport.timeouts[:-1])
    assert waits_in_iterations <= (1 - FINISH_SHARE) * budget + 1e-9
    # a fallback or a plan that avoids the silent drone's committed motion, never a crash
    assert plans[0].positions.shape == (cfg.horizon + 1, 3)


def test_no_waiting_when_everyone_answers() -> None:
    cfg = PlannerConfig(horizon=10, dt=0.1, replan_period=0.5)
    clock = FakeTime()
    transport = WaitsOnClock(clock)
    req = two_drones(cfg)
    agents = {i: Agent(i, cfg) for i in range(2)}
    stats = RoundStats()
    plans = run_round(agents, req, transport, clock.now + 0.8, clock, stats)
    assert transport.timeouts == [] and stats.missing == 0 and not stats.cut
    lockstep = FleetPlanner(cfg).plan(req)
    for i in range(2):
        np.testing.assert_array_equal(plans[i].accelerations, lockstep.plans[i].accelerations)
