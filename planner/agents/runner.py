"""The round protocol: moves agents' messages over a Transport; the agents never see the network.

`run_round` drives any set of agents through one replan round, phase by phase: each phase first
sends what every agent of the set has to say, then lets each receive what arrived. With the
whole fleet in the set and no waiting (`run_lockstep`) it is the in-process fleet; with the
agents of one process and a round deadline it is one thread, process or machine per drone
(planner/agents/host.py). Both run the same code, so "plans over zenoh equal lockstep plans" is a
test, not a hope.

The round has a deadline, not per-receive timeouts: each receive waits at most its fair share of
the time left (the time left over the receives the round may still need, and at least GRACE),
and returns at once when every sender has answered; a neighbour that has posted its Final is
not waited for. So a round in which everyone answers costs no waiting, and a silent neighbour
costs the round its deadline, never more (with a 0.2 s timeout per receive it cost
2 x 45 x 0.2 = 18 s). Once the iterating time is up (the deadline less a share kept for the
Finals and the certificate) the agents stop iterating where they are.

No message is needed for safety (planner/safety/certificate.py): a lost Hello is rebuilt from the
request, a lost Trajectory or Copies leaves the last one in use, and a lost Final makes its
sender count as not talking. The Final is sent FINAL_COPIES times, since it is the one loss
that costs the receiver its full plan.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from planner.admm.coordination import coordinate_many
from planner.admm.prediction import solve_predictions
from planner.agents.agent import Agent
from planner.protocol.messages import Copies, Final, Hello, Message, Trajectory
from planner.protocol.plan import Plan, ReplanRequest
from planner.protocol.transport import Transport

FINAL_COPIES = 3

GRACE = 0.05
"""[s] A receive waits at least this long (within the iterating time) before it counts a
message as missing: on a loaded machine a neighbour's answer can take a few scheduler slices,
and the fair share alone is short early in a round (it assumes every iteration is needed)."""

FINISH_SHARE = 0.2
"""Share of a round's time kept for the Finals, the certificate and the plan's way back: the
agents stop iterating when only this share of the time to the deadline is left."""


@dataclass
class RoundStats:
    """What one round of a set of agents saw of the network.

    Attributes:
        missing: Messages waited for that had not arrived when the wait ended (lost, late, or a
            silent neighbour).
        cut: True when the iterating time ran out before the stopping rule stopped every agent.
        waited: [s] spent blocked in receives (the rest of the round is the agents' work).
    """

    missing: int = 0
    cut: bool = False
    waited: float = 0.0


class _Clock:
    """The round's time budget: how long the next receive may wait."""

    def __init__(self, deadline: float | None, clock: Callable[[], float],
                 max_iterations: int) -> None:
        self.deadline = deadline
        self.clock = clock
        self.max_iterations = max_iterations
        now = clock()
        reserve = 0.0 if deadline is None else FINISH_SHARE * max(deadline - now, 0.0)
        self.iterate_until = None if deadline is None else deadline - reserve

    def share(self, iteration: int) -> float:
        """[s] the receive of an agent at `iteration` may wait: the time left over the
        receives still to come (two per iteration left, and the Finals), at least GRACE but
        within the iterating time (the Finals' receive: half the time left)."""
        if self.deadline is None or self.iterate_until is None:
            return 0.0
        now = self.clock()
        if iteration >= self.max_iterations:
            return max(self.deadline - now, 0.0) / 2
        phases = 2 * max(self.max_iterations - iteration, 0) + 2
        share = max(max(self.deadline - now, 0.0) / phases, GRACE)
        return max(min(share, self.iterate_until - now), 0.0)

    def iterating(self) -> bool:
        return self.iterate_until is None or self.clock() < self.iterate_until


def _typed(box: Mapping[int, object], kind: type) -> dict:
    return {k: v for k, v in box.items() if isinstance(v, kind)}


def run_round(
    agents: Mapping[int, Agent],
    request: ReplanRequest,
    transport: Transport,
    deadline: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    stats: RoundStats | None = None,
) -> dict[int, Plan]:
    """One replan round of `agents`, done by `deadline` (on `clock` [s]; None: no waiting).

    Every agent finishes the round by the deadline whatever arrives; what did not arrive is
    handled by the rules above (and counted in `stats`).
    """
    rid = request.round_id
    stats = stats if stats is not None else RoundStats()
    cap = min((a.config.max_iterations for a in agents.values()), default=0)
    budget = _Clock(deadline, clock, cap)

    def receive(i: int, key: tuple[str, int, int], senders: Iterable[int],
                iteration: int) -> dict[int, Message]:
        wanted = list(senders)
        finished: list[int] = []
        if key[0] in ("trajectory", "copies") and wanted and deadline is not None:
            # A neighbour that has stopped sends no more of this round: do not wait for it.
            done = transport.receive(i, ("final", rid, 0), wanted, 0.0)
            finished = [j for j in wanted if j in done]
            wanted = [j for j in wanted if j not in done]
        tick = time.perf_counter()
        box = transport.receive(i, key, wanted, budget.share(iteration))
        stats.waited += time.perf_counter() - tick
        stats.missing += sum(1 for j in wanted if j not in box)
        if finished:
            # But take what it sent before its Final: a neighbour that stopped at this
            # iteration sent this exchange's message first. Skipping it made the saved duals,
            # and so the next round's plans, depend on which agent finished first (5.7e-7 m
            # over zenoh against lockstep on a loaded machine).
            box.update(transport.receive(i, key, finished, 0.0))
        return box

    for agent in agents.values():
        transport.send(agent.start(request), agent.neighbours)
    for i, agent in agents.items():
        box = receive(i, ("hello", rid, 0), agent.neighbours, 0)
        agent.linearise(_typed(box, Hello))
    running = dict(agents)
    while running:
        # Like the coordination below, the prediction QPs are solved in one batch.
        calls = [agent.prediction_call() for agent in running.values()]
        tick = time.perf_counter()
        predictions = solve_predictions(calls)
        share = (time.perf_counter() - tick) / len(calls)
        for agent, result in zip(running.values(), predictions):
            transport.send(agent.predicted(result, share), agent.neighbours)
        # The coordination QPs of all agents in the set are solved in one batch (the same
        # results as one by one; it shares the numpy calls between agents).
        problems = {}
        for i, agent in running.items():
            box = receive(i, ("trajectory", rid, agent.iteration), agent.neighbours,
                          agent.iteration)
            problem = agent.projection(_typed(box, Trajectory))
            if problem is not None:
                problems[i] = problem
        tick = time.perf_counter()
        results = coordinate_many(list(problems.values()))
        share = (time.perf_counter() - tick) / max(len(problems), 1)
        for i, projected in zip(problems, results):
            copies = running[i].mediate(projected, share)
            if copies is not None:
                transport.send(copies, copies.receivers)
        stopped = []
        for i, agent in running.items():
            box = receive(i, ("copies", rid, agent.iteration), agent.coupled, agent.iteration)
            if agent.exchange(_typed(box, Copies)):
                stopped.append(i)
        # An agent also stops once a neighbour has posted its Final: without lost messages the
        # whole component stops together anyway; with them, the stop spreads one hop per
        # iteration. (Receiving does not consume: the Finals stay for the certificate.)
        stopped += [
            i for i, agent in running.items()
            if i not in stopped and transport.receive(i, ("final", rid, 0), agent.neighbours, 0.0)
        ]
        if not budget.iterating() and len(stopped) < len(running):
            # Out of iterating time: stop where we are (the plan is still certified or not
            # flown, planner/safety/certificate.py).
            stats.cut = True
            stopped += [i for i in running if i not in stopped]
        for i in stopped:
            agent = running.pop(i)
            final = agent.final()
            for _ in range(FINAL_COPIES):
                transport.send(final, agent.neighbours)
    plans = {}
    for i, agent in agents.items():
        box = receive(i, ("final", rid, 0), agent.neighbours, cap)
        plans[i] = agent.finish(agent.check(_typed(box, Final)))
    return plans


def run_lockstep(
    agents: Mapping[int, Agent], request: ReplanRequest, transport: Transport
) -> dict[int, Plan]:
    """One replan round of all `agents`, phase by phase in this thread, without waiting."""
    return run_round(agents, request, transport)


def run_agent(
    agent: Agent, request: ReplanRequest, transport: Transport, budget: float = 1.0,
    clock: Callable[[], float] = time.monotonic,
) -> Plan:
    """One replan round of a single agent, done within `budget` [s] from now."""
    return run_round({agent.index: agent}, request, transport, clock() + budget, clock)[
        agent.index
    ]
