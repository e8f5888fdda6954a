"""The agents of some drones in one process, planning with their neighbours over zenoh.

`AgentHost` subscribes to the fleet's requests (planner/protocol/zenoh_transport.py has the keys),
holds a liveliness token per drone while it lives, and for each request runs its agents'
round (`planner.agents.runner.run_round`) by the request's budget, then puts each plan. Its agents
persist between rounds (warm starts, fallbacks); a restarted host starts from the flown plans
the request carries, so it rejoins at the next round.

Requests arrive in zenoh's thread and are handed to the thread that calls `serve`; when
several arrive during a round only the newest is planned (the others are already late).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable
from typing import Any

import numpy as np

from planner.agents.agent import Agent
from planner.agents.runner import RoundStats, run_round
from planner.config import PlannerConfig
from planner.exceptions import WireError
from planner.protocol import wire
from planner.protocol.plan import Plan
from planner.protocol.zenoh_transport import (
    DropLog,
    ZenohTransport,
    alive_key,
    congestion_control,
    plan_key,
    request_key,
)

logger = logging.getLogger(__name__)

POLL = 0.2
"""[s] How often `serve` looks at its stop event while no request comes."""


class AgentHost:
    """The agents of `drones` of fleet `fleet` over the zenoh `session` (the caller's).

    Attributes:
        rounds: Rounds planned.
        transport: The agents' ZenohTransport (its counters: sent, sent_bytes, drops).
        last_stats: The network statistics of the last round.
    """

    def __init__(self, session: Any, fleet: str, drones: Iterable[int],
                 block: bool = True) -> None:
        self.session = session
        self.fleet = fleet
        self.drones = sorted(set(drones))
        self.block = block  # ZenohTransport's, and the plans' puts
        self.transport = ZenohTransport(session, fleet, self.drones, block=block)
        self.config: PlannerConfig | None = None
        self.agents: dict[int, Agent] = {}
        self.rounds = 0
        self.last_round = -1
        self.last_stats = RoundStats()
        self.request_drops = DropLog(f"requests to agents {self.drones}")
        self._cond = threading.Condition()
        self._pending: tuple[wire.RequestEnvelope, float] | None = None
        self._plans = {
            i: session.declare_publisher(
                plan_key(fleet, i), express=True, congestion_control=congestion_control(block),
            )
            for i in self.drones
        }
        self._requests = session.declare_subscriber(request_key(fleet), self._on_request)
        self._tokens = [session.liveliness().declare_token(alive_key(fleet, i))
                        for i in self.drones]
        logger.info("agents %s of fleet %r ready", self.drones, fleet)

    def _on_request(self, sample: Any) -> None:  # zenoh's thread
        arrived = time.monotonic()
        try:
            envelope = wire.decode_request(sample.payload.to_bytes(), self.fleet)
        except WireError as e:
            self.request_drops.drop(e.reason, str(e))
            return
        except Exception as e:  # never into zenoh's thread
            self.request_drops.drop("malformed", f"{type(e).__name__}: {e}")
            return
        with self._cond:
            self._pending = (envelope, arrived)
            self._cond.notify_all()

    def next_request(self, timeout: float) -> tuple[wire.RequestEnvelope, float] | None:
        """The newest request not yet planned and its arrival time, or None after `timeout`."""
        with self._cond:
            if self._pending is None:
                self._cond.wait(timeout)
            pending, self._pending = self._pending, None
        return pending

    def serve(self, stop: threading.Event, rounds: int | None = None) -> None:
        """Plan every request until `stop` is set (or `rounds` rounds are planned)."""
        while not stop.is_set() and (rounds is None or self.rounds < rounds):
            pending = self.next_request(POLL)
            if pending is not None:
                self.plan(*pending)

    def plan(self, envelope: wire.RequestEnvelope, arrived: float) -> dict[int, Plan]:
        """One round of the local agents for `envelope`, done by arrival + budget [s]."""
        request, config = envelope.request, envelope.config
        rid = request.round_id
        if rid <= self.last_round:
            if rid < self.last_round - 1:
                # A new station counts rounds from 0 again: start afresh.
                logger.info("round %d after %d: a new station; agents restart", rid,
                            self.last_round)
                self.transport.forget_round(-1)
                self.transport = self._fresh_transport()
                self.agents = {}
                self.last_round = -1
            else:
                return {}
        if config != self.config:
            self.config, self.agents = config, {}
            self.transport.horizon = config.horizon
        active = np.ones(request.size, bool) if request.active is None else request.active
        local = [i for i in self.drones if i < request.size and active[i]]
        adj = np.asarray(request.adjacency, bool) & active[None, :] & active[:, None]
        agents = {}
        for i in local:
            if i not in self.agents:
                self.agents[i] = Agent(i, config)
            agents[i] = self.agents[i]
            self.transport.expect(i, rid, (int(j) for j in np.flatnonzero(adj[i])))
        stats = RoundStats()
        started = time.monotonic()
        plans = run_round(agents, request, self.transport, arrived + envelope.budget,
                          stats=stats)
        for i, plan in plans.items():
            span = agents[i].iteration_span
            iterating = 0.0 if span is None else span[1] - span[0]
            report = wire.PlanReport(plan, stats.missing, iterating)
            self._plans[i].put(wire.encode_plan(report, self.fleet))
        self.transport.forget_round(rid)
        self.last_round = rid
        self.last_stats = stats
        self.rounds += 1
        logger.debug("round %d of agents %s: %.1f ms after the request arrived (%.1f ms "
                     "waiting, %.1f ms queued), %d missing", rid, local,
                     1e3 * (time.monotonic() - arrived), 1e3 * stats.waited,
                     1e3 * (started - arrived), stats.missing)
        if stats.cut:
            logger.warning("round %d of agents %s cut at its deadline (%d messages missing)",
                           rid, local, stats.missing)
        return plans

    def _fresh_transport(self) -> ZenohTransport:
        self.transport.close()
        return ZenohTransport(self.session, self.fleet, self.drones, block=self.block)

    def close(self) -> None:
        """Withdraw the liveliness tokens, subscribers and publishers (the session stays)."""
        for obj in [*self._tokens, self._requests, *self._plans.values()]:
            try:
                obj.undeclare()
            except Exception as e:  # the session may be closed already
                logger.debug("undeclare: %s", e)
        self._tokens = []
        self._plans = {}
        self.transport.close()
