"""Runners move an agent's messages over a Transport; the agents never see the network.

`run_lockstep` runs every agent of one process phase by phase (no waiting, no threads): the
in-process fleet. `run_agent` runs one agent with blocking receives and timeouts: one process
or machine per drone.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping

from planner.admm import Agent
from planner.messages import Copy, Final, Hello, Trajectory, Verdict
from planner.plan import Plan, ReplanRequest
from planner.transport import Transport

logger = logging.getLogger(__name__)


def _typed(box: Mapping[int, object], kind: type) -> dict:
    return {k: v for k, v in box.items() if isinstance(v, kind)}


def _merge(margins: tuple[float, ...], verdicts: Iterable[Verdict]) -> tuple[float, ...]:
    out = list(margins)
    for v in verdicts:
        out = [min(a, b) for a, b in zip(out, v.margins)]
    return tuple(out)


def run_lockstep(
    agents: Mapping[int, Agent], request: ReplanRequest, transport: Transport
) -> dict[int, Plan]:
    """One replan round of all `agents`, phase by phase in this thread."""
    rid = request.round_id
    for agent in agents.values():
        transport.send(agent.start(request), agent.neighbours)
    for i, agent in agents.items():
        box = transport.receive(i, ("hello", rid, 0), agent.neighbours, 0.0)
        agent.linearise(_typed(box, Hello))
    running = dict(agents)
    done: set[int] = set()
    while running:
        for agent in running.values():
            transport.send(agent.predict(), agent.neighbours)
        for i, agent in running.items():
            box = transport.receive(i, ("trajectory", rid, agent.iteration), agent.neighbours, 0.0)
            for copy in agent.coordinate(_typed(box, Trajectory)):
                transport.send(copy, [copy.receiver])
        stopped = []
        for i, agent in running.items():
            box = transport.receive(i, ("copy", rid, agent.iteration), agent.coupled, 0.0)
            if agent.exchange(_typed(box, Copy)):
                stopped.append(i)
        # An agent also stops once a neighbour has: without lost messages the whole component
        # stops together anyway; with them, the stop spreads one hop per iteration.
        stopped += [i for i, a in running.items() if i not in stopped and done & set(a.neighbours)]
        done.update(stopped)
        for i in stopped:
            del running[i]
    for agent in agents.values():
        transport.send(agent.final(), agent.neighbours)
    margins: dict[int, tuple[float, ...]] = {}
    for i, agent in agents.items():
        box = transport.receive(i, ("final", rid, 0), agent.neighbours, 0.0)
        margins[i] = agent.check(_typed(box, Final))
    hops = max((a.diameter for a in agents.values()), default=0)
    for hop in range(1, hops + 1):
        for i, agent in agents.items():
            if hop <= agent.diameter:
                transport.send(Verdict(i, rid, hop, margins[i]), agent.neighbours)
        for i, agent in agents.items():
            if hop <= agent.diameter:
                box = _typed(transport.receive(i, ("verdict", rid, hop), agent.neighbours, 0.0),
                             Verdict)
                margins[i] = _merge(margins[i], box.values())  # type: ignore[arg-type]
    return {i: agent.finish(margins[i]) for i, agent in agents.items()}


def run_agent(
    agent: Agent, request: ReplanRequest, transport: Transport, timeout: float = 0.2
) -> Plan:
    """One replan round of a single agent; each receive waits up to `timeout` [s].

    A neighbour that stays silent is planned without (its last trajectory is kept) and makes
    the round's certificate fail, so the drone falls back rather than trusting stale data.
    """
    rid = request.round_id
    i = agent.index
    transport.send(agent.start(request), agent.neighbours)
    agent.linearise(_typed(transport.receive(i, ("hello", rid, 0), agent.neighbours, timeout),
                           Hello))
    while True:
        transport.send(agent.predict(), agent.neighbours)
        box = transport.receive(i, ("trajectory", rid, agent.iteration), agent.neighbours, timeout)
        for copy in agent.coordinate(_typed(box, Trajectory)):
            transport.send(copy, [copy.receiver])
        box = transport.receive(i, ("copy", rid, agent.iteration), agent.coupled, timeout)
        if agent.exchange(_typed(box, Copy)):
            break
        # A neighbour that has posted its final plan has stopped: stop too (receive does not
        # consume, so this peek leaves the plans for the certificate below).
        if transport.receive(i, ("final", rid, 0), agent.neighbours, 0.0):
            break
    transport.send(agent.final(), agent.neighbours)
    box = transport.receive(i, ("final", rid, 0), agent.neighbours, timeout)
    margins = agent.check(_typed(box, Final))
    for hop in range(1, agent.diameter + 1):
        transport.send(Verdict(i, rid, hop, margins), agent.neighbours)
        box = transport.receive(i, ("verdict", rid, hop), agent.neighbours, timeout)
        margins = _merge(margins, _typed(box, Verdict).values())
    return agent.finish(margins)
