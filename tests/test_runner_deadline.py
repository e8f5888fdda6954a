"""The round deadline: an agent finishes its round by the deadline whatever arrives."""

from __future__ import annotations

import threading
import time

import numpy as np

from planner.agents.agent import Agent
from planner.agents.fleet import FleetPlanner
from planner.agents.runner import FINISH_SHARE, RoundStats, run_round
from planner.config import PlannerConfig
from planner.protocol.messages import Copies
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


class FastFinishes(InProcessTransport):
    """The race of a loaded machine, forced: after the last drone of the slow set sends its
    Copies of an iteration, its thread is held until drone `fast` has taken them (it posted
    its next Trajectory, or its Final when it stopped at that iteration). The slow set then
    finds `fast`'s Final already posted when it turns to `fast`'s Copies."""

    def __init__(self, last_slow: int, fast: int) -> None:
        super().__init__()
        self.last_slow, self.fast = last_slow, fast
        self.finished_first = 0

    def send(self, msg, receivers) -> None:
        super().send(msg, receivers)
        if not (isinstance(msg, Copies) and msg.sender == self.last_slow):
            return
        final = ("final", msg.round_id, 0)
        after = ("trajectory", msg.round_id, msg.iteration + 1)
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            if self.receive(msg.sender, final, [self.fast], 0.0):
                self.finished_first += 1
                return
            if self.receive(msg.sender, after, [self.fast], 0.0):
                return
            time.sleep(0.001)


def _plan_into(plans: dict, agents: dict, request: ReplanRequest, transport, deadline: float,
               ) -> None:
    plans.update(run_round(agents, request, transport, deadline))


def test_a_neighbour_that_finishes_first_still_gives_its_last_copies() -> None:
    """Agents in two threads (as two processes over zenoh) plan exactly as in lockstep, even
    when one finishes its round first: what it sent before its Final is still taken (when it
    was not, the saved duals differed and the next round's plans by 6e-7 m)."""
    cfg = PlannerConfig(horizon=10, dt=0.1, replan_period=0.5, max_iterations=30)
    starts = np.array([[0.0, 0.0, 1.0], [1.2, 0.0, 1.0], [0.6, 0.8, 1.0]])
    goals = np.array([[1.2, 0.0, 1.0], [0.0, 0.0, 1.0], [0.6, -0.8, 1.0]])
    req = ReplanRequest(0, 0.0, starts, np.zeros((3, 3)), goals, ~np.eye(3, dtype=bool))
    lockstep = FleetPlanner(cfg)
    transport = FastFinishes(last_slow=1, fast=2)
    sets = [{0: Agent(0, cfg), 1: Agent(1, cfg)}, {2: Agent(2, cfg)}]
    flown = None
    for r in range(3):
        plans: dict = {}
        request = ReplanRequest(r, req.t0, req.positions, req.velocities, goals,
                                req.adjacency, flown=flown)
        deadline = time.monotonic() + 20.0  # a deadline: the path that agents over zenoh take
        threads = [threading.Thread(target=_plan_into, args=(plans, s, request, transport,
                                                             deadline)) for s in sets]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30.0)
        want = lockstep.plan(req)
        assert set(plans) == {0, 1, 2}
        for i in range(3):
            assert plans[i].iterations == want.plans[i].iterations
            np.testing.assert_array_equal(plans[i].positions, want.plans[i].positions,
                                          err_msg=f"round {r}, drone {i}")
        flown = tuple(plans[i] for i in range(3))
        t1 = (r + 1) * cfg.replan_period
        samples = [p.sample(t1) for p in flown]
        req = ReplanRequest(r + 1, t1, np.array([s[0] for s in samples]),
                            np.array([s[1] for s in samples]), goals, req.adjacency)
    assert transport.finished_first > 0  # the race was run
