"""The round protocol: moves agents' messages over a Transport; the agents never see the network.

`run_round` drives any set of agents through one replan round, phase by phase: each phase first
sends what every agent of the set has to say, then lets each receive what arrived. With the
whole fleet in the set and no waiting (`run_lockstep`) it is the in-process fleet; with one
agent and a timeout per receive (`run_agent`) it is one thread, process or machine per drone.
Both run the same code, so "threaded plans equal lockstep plans" is a test, not a hope.

No message is needed for safety (planner/certificate.py): a lost Hello is rebuilt from the
request, a lost Trajectory or Copy leaves the last one in use, and a lost Final makes its
sender count as not talking. The Final is sent FINAL_COPIES times, since it is the one loss
that costs the receiver its full plan.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

from planner.admm import Agent
from planner.coordination import coordinate_many
from planner.messages import Copy, Final, Hello, Trajectory
from planner.plan import Plan, ReplanRequest
from planner.prediction import solve_predictions
from planner.transport import Transport

FINAL_COPIES = 2


def _typed(box: Mapping[int, object], kind: type) -> dict:
    return {k: v for k, v in box.items() if isinstance(v, kind)}


def run_round(
    agents: Mapping[int, Agent], request: ReplanRequest, transport: Transport,
    timeout: float = 0.0,
) -> dict[int, Plan]:
    """One replan round of `agents`; each receive waits up to `timeout` [s] for its senders."""
    rid = request.round_id
    for agent in agents.values():
        transport.send(agent.start(request), agent.neighbours)
    for i, agent in agents.items():
        box = transport.receive(i, ("hello", rid, 0), agent.neighbours, timeout)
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
            box = transport.receive(i, ("trajectory", rid, agent.iteration), agent.neighbours,
                                    timeout)
            problem = agent.projection(_typed(box, Trajectory))
            if problem is not None:
                problems[i] = problem
        tick = time.perf_counter()
        results = coordinate_many(list(problems.values()))
        share = (time.perf_counter() - tick) / max(len(problems), 1)
        for i, projected in zip(problems, results):
            for copy in running[i].mediate(projected, share):
                transport.send(copy, [copy.receiver])
        stopped = []
        for i, agent in running.items():
            box = transport.receive(i, ("copy", rid, agent.iteration), agent.coupled, timeout)
            if agent.exchange(_typed(box, Copy)):
                stopped.append(i)
        # An agent also stops once a neighbour has posted its Final: without lost messages the
        # whole component stops together anyway; with them, the stop spreads one hop per
        # iteration. (Receiving does not consume: the Finals stay for the certificate.)
        stopped += [
            i for i, agent in running.items()
            if i not in stopped and transport.receive(i, ("final", rid, 0), agent.neighbours, 0.0)
        ]
        for i in stopped:
            agent = running.pop(i)
            final = agent.final()
            for _ in range(FINAL_COPIES):
                transport.send(final, agent.neighbours)
    plans = {}
    for i, agent in agents.items():
        box = transport.receive(i, ("final", rid, 0), agent.neighbours, timeout)
        plans[i] = agent.finish(agent.check(_typed(box, Final)))
    return plans


def run_lockstep(
    agents: Mapping[int, Agent], request: ReplanRequest, transport: Transport
) -> dict[int, Plan]:
    """One replan round of all `agents`, phase by phase in this thread, without waiting."""
    return run_round(agents, request, transport, 0.0)


def run_agent(
    agent: Agent, request: ReplanRequest, transport: Transport, timeout: float = 0.2
) -> Plan:
    """One replan round of a single agent; each receive waits up to `timeout` [s]."""
    return run_round({agent.index: agent}, request, transport, timeout)[agent.index]
