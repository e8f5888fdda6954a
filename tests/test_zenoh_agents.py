"""Planner agents over zenoh on loopback, in this process: the same plans as in-process, bad
messages dropped and counted, membership by liveliness, authentication."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.planning.zenoh_planner import ZenohFleet
from gcs.ports import HOST, free_tcp_port
from planner.agents.fleet import FleetPlanner
from planner.agents.host import AgentHost
from planner.config import PlannerConfig
from planner.exceptions import TransportError
from planner.protocol import wire_frame, wire_messages
from planner.protocol.messages import Copies, Hello
from planner.protocol.plan import ReplanRequest
from planner.protocol.zenoh_transport import (
    ZenohTransport,
    admm_key,
    fleet_key,
    open_session,
    request_key,
)

FLEET = "test"
CONFIG = PlannerConfig(horizon=10, dt=0.1, replan_period=0.5, max_iterations=30)


def wait_until(condition: Any, timeout: float = 5.0) -> bool:
    """Poll `condition` every 10 ms for at most `timeout` [s]."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return True
        time.sleep(0.01)
    return bool(condition())


@pytest.fixture
def endpoint() -> str:
    return f"tcp/{HOST}:{free_tcp_port()}"


@pytest.fixture
def router(endpoint: str) -> Iterator[Any]:
    session = open_session(None, {"mode": "router", "listen/endpoints": [endpoint]})
    yield session
    session.close()


def crossing(round_id: int = 0, t0: float = 0.0) -> ReplanRequest:
    """Three drones swapping places on a line (complete graph)."""
    starts = np.array([[0.0, 0.0, 1.0], [1.2, 0.0, 1.0], [0.6, 0.8, 1.0]])
    goals = np.array([[1.2, 0.0, 1.0], [0.0, 0.0, 1.0], [0.6, -0.8, 1.0]])
    return ReplanRequest(round_id, t0, starts, np.zeros((3, 3)), goals, ~np.eye(3, dtype=bool))


class Hosts:
    """AgentHosts in threads of this process, each with its own session (as processes would)."""

    def __init__(self, endpoint: str, groups: list[list[int]]) -> None:
        self.stop = threading.Event()
        self.sessions = [open_session(None, {"connect/endpoints": [endpoint]}) for _ in groups]
        self.hosts = [AgentHost(s, FLEET, g) for s, g in zip(self.sessions, groups)]
        self.threads = [threading.Thread(target=h.serve, args=(self.stop,), daemon=True)
                        for h in self.hosts]
        for t in self.threads:
            t.start()

    def close(self) -> None:
        self.stop.set()
        for t in self.threads:
            t.join(5.0)
        for h, s in zip(self.hosts, self.sessions):
            h.close()
            s.close()


def test_agents_over_zenoh_plan_as_in_process(router: Any, endpoint: str) -> None:
    hosts = Hosts(endpoint, [[0, 1], [2]])  # two drones in one process, one in another
    fleet = ZenohFleet(CONFIG, FLEET, budget=20.0, size=3, session=router)
    try:
        fleet.wait_for_agents(timeout=10.0)
        here = FleetPlanner(CONFIG)
        req = crossing()
        for r in range(3):
            got, want = fleet.plan(req), here.plan(req)
            assert got.iterations == want.iterations
            for a, b in zip(got.plans, want.plans):
                assert a is not None and b is not None
                # exactly: the same code on the same floats (a neighbour that finished first
                # once cost the next round 5.7e-7 m; test_runner_deadline.py forces that race)
                np.testing.assert_array_equal(
                    a.positions, b.positions,
                    err_msg=f"round {r}, {got.messages_lost} messages missing over zenoh")
                assert a.candidate == b.candidate
            # fly the plans for one period, on both sides alike
            t1 = (r + 1) * CONFIG.replan_period
            samples = [p.sample(t1) for p in want.plans if p]
            req = ReplanRequest(r + 1, t1, np.array([s[0] for s in samples]),
                                np.array([s[1] for s in samples]), req.references,
                                req.adjacency)
        sent = sum(h.transport.sent_bytes for h in hosts.hosts)
        assert sent > 0
        for h in hosts.hosts:  # only late second copies of Finals, after their round
            assert set(h.transport.drops.counts) <= {"stale"}
    finally:
        hosts.close()
        fleet.close_blocking()


def test_the_agents_of_one_transport_hand_messages_over_in_memory() -> None:
    """Drones 0 and 1 in one process: what 0 says to 1 is not put (and not decoded), with
    the same neighbour rule; what it says to drone 2 elsewhere is put, with 2's row only."""
    n = CONFIG.horizon
    session = open_session(None, {})
    puts: list[tuple[str, Any]] = []
    tap = session.declare_subscriber(fleet_key(FLEET, "admm", "**"), lambda s: puts.append(
        (str(s.key_expr), wire_messages.decode(s.payload.to_bytes(), FLEET))))
    transport = ZenohTransport(session, FLEET, [0, 1], horizon=n)
    try:
        transport.expect(1, 5, [0, 2])
        hello = Hello(0, 5, np.zeros(3), np.zeros(3), np.zeros((n + 1, 3)), np.zeros((n + 1, 3)))
        transport.send(hello, [1])
        assert transport.sent == 0
        assert transport.receive(1, ("hello", 5, 0), [0], 0.0)[0] is hello
        w = np.stack([np.ones((n, 3)), 2 * np.ones((n, 3))])
        transport.send(Copies(0, 5, 2, (1, 2), w, np.zeros((2, n, 3))), [1, 2])
        here = transport.receive(1, ("copies", 5, 2), [0], 0.0)[0]
        assert isinstance(here, Copies) and here.row(1) is not None
        np.testing.assert_array_equal(here.w[here.row(1)], w[0])
        assert wait_until(lambda: len(puts) == 1) and transport.sent == 1
        key, there = puts[0]
        assert key == admm_key(FLEET, 0, "copies", [2])
        assert there.receivers == (2,)
        np.testing.assert_array_equal(there.w[0], w[1])
        transport.expect(1, 6, [2])  # in round 6, 0 is not 1's neighbour
        transport.send(Hello(0, 6, np.zeros(3), np.zeros(3), np.zeros((n + 1, 3)),
                             np.zeros((n + 1, 3))), [1])
        assert transport.receive(1, ("hello", 6, 0), [0], 0.0) == {}
        assert transport.drops.counts["neighbour"] == 1
    finally:
        transport.close()
        tap.undeclare()
        session.close()


def test_bad_messages_are_dropped_and_counted(router: Any, endpoint: str) -> None:
    hosts = Hosts(endpoint, [[0]])
    host = hosts.hosts[0]
    # a client: through the router only (a peer may be switching to a direct link to the
    # agents' peer, which loses what is sent meanwhile)
    sender = open_session(None, {"mode": "client", "connect/endpoints": [endpoint]})
    try:
        host.transport.horizon = CONFIG.horizon
        host.transport.expect(0, 5, [1])  # in round 5, drone 0 talks to drone 1 only
        n = CONFIG.horizon
        good = Hello(1, 5, np.zeros(3), np.zeros(3), np.zeros((n + 1, 3)), np.zeros((n + 1, 3)))
        data = wire_messages.encode(good, FLEET)
        other_version = data[:2] + bytes([wire_frame.VERSION + 1]) + data[3:]
        nan = wire_messages.encode(Hello(1, 5, np.full(3, np.nan), np.zeros(3),
                                         np.zeros((n + 1, 3)), np.zeros((n + 1, 3))), FLEET)
        stranger = wire_messages.encode(Hello(3, 5, np.zeros(3), np.zeros(3),
                                              np.zeros((n + 1, 3)), np.zeros((n + 1, 3))), FLEET)
        short = wire_messages.encode(Hello(1, 5, np.zeros(3), np.zeros(3), np.zeros((n, 3)),
                                           np.zeros((n, 3))), FLEET)
        w = np.stack([np.ones((n, 3)), 2 * np.ones((n, 3))])
        bundle = wire_messages.encode(Copies(1, 5, 2, (0, 4), w, np.zeros((2, n, 3))), FLEET)
        w_nan = w.copy()
        w_nan[1] = np.nan
        bad_bundle = wire_messages.encode(Copies(1, 5, 2, (0, 4), w_nan, np.zeros((2, n, 3))),
                                          FLEET)
        to0 = [0]
        puts = [
            (admm_key(FLEET, 1, "hello", to0), b"garbage"),
            (admm_key(FLEET, 1, "hello", to0), other_version),
            (admm_key(FLEET, 1, "hello", to0), nan),
            (admm_key(FLEET, 1, "hello", [0, 4]), short),
            (admm_key(FLEET, 3, "hello", to0), stranger),
            (admm_key(FLEET, 2, "hello", to0), data),  # the key says 2, the header 1
            (admm_key(FLEET, 1, "copies", [0, 3]), bundle),  # the bundle is to 0 and 4
            (admm_key(FLEET, 1, "copies", [0, 4]), bad_bundle),  # a NaN in 4's copy
            (admm_key(FLEET, 1, "final", to0), data),  # a hello on a final's key
            (admm_key(FLEET, 1, "hello", [2]), data),  # to another drone: not received
            (request_key(FLEET), b"not a request"),
            (admm_key(FLEET, 1, "hello", to0), data),  # the good messages
            (admm_key(FLEET, 1, "copies", [0, 4]), bundle),
        ]
        publishers = {key: sender.declare_publisher(key) for key, _ in puts}
        # a put before the subscriber's declaration has reached the sender goes nowhere
        matched = [p for key, p in publishers.items() if not key.endswith("to/2")]
        assert wait_until(lambda: all(p.matching_status.matching for p in matched))
        for key, payload in puts:
            publishers[key].put(payload)
        counts = host.transport.drops.counts
        assert wait_until(lambda: host.transport.received == 2 and sum(counts.values()) == 9), (
            host.transport.received, dict(counts))
        assert dict(counts) == {"shape": 2, "version": 1, "nan": 2, "neighbour": 1,
                                "malformed": 3}
        assert wait_until(lambda: host.request_drops.total == 1)
        got = host.transport.receive(0, ("copies", 5, 2), [1], 0.0)
        assert set(got) == {1}
        copies = got[1]
        assert isinstance(copies, Copies) and copies.row(0) == 0
        np.testing.assert_array_equal(copies.w[0], np.ones((n, 3)))
        got = host.transport.receive(0, ("hello", 5, 0), [1], 0.0)
        assert set(got) == {1}
    finally:
        sender.close()
        hosts.close()


def test_liveliness_says_which_agents_are_alive(router: Any, endpoint: str) -> None:
    fleet = ZenohFleet(CONFIG, FLEET, budget=1.0, size=3, session=router)
    hosts = Hosts(endpoint, [[0], [2]])
    try:
        fleet.wait_for_agents([0, 2], timeout=10.0)
        with pytest.raises(Exception, match=r"no planner agent for drones \[1\]"):
            fleet.wait_for_agents(timeout=0.2)
        hosts.hosts[1].close()
        assert wait_until(lambda: fleet.alive() == {0})
    finally:
        hosts.close()
        fleet.close_blocking()


ZENOH_CONFIGS = Path(__file__).resolve().parent.parent / "config" / "zenoh"


def routed_put(session: Any, key: str, payload: bytes, timeout: float) -> float | None:
    """Put `payload` on `key` once `session` knows a subscriber of it, and return how long
    that took [s]; None when it did not within `timeout` [s] (the payload is put anyway)."""
    publisher = session.declare_publisher(key)
    try:
        start = time.monotonic()
        routed = wait_until(lambda: publisher.matching_status.matching, timeout)
        took = time.monotonic() - start
        publisher.put(payload)
        return took if routed else None
    finally:
        publisher.undeclare()


def test_a_peer_with_wrong_credentials_cannot_publish_into_the_fleet(
    tmp_path: Path, endpoint: str
) -> None:
    """The shipped multi-machine configs, pointed at loopback: the router with its users'
    dictionary, agents with their password, intruders with a wrong one. All take the same
    route (the agent's config and endpoint, the same key, a put once the route is known):
    each agent's put arrives; an intruder, given five times as long as the agents took to
    learn the route, never learns of the subscriber, and its put never arrives."""
    users = tmp_path / "users.txt"
    users.write_text((ZENOH_CONFIGS / "users.example.txt").read_text())
    router = open_session(ZENOH_CONFIGS / "router.json5", {
        "listen/endpoints": [endpoint], "transport/auth/usrpwd/dictionary_file": str(users),
    })
    got: list[bytes] = []
    sub = router.declare_subscriber(request_key(FLEET), lambda s: got.append(s.payload.to_bytes()))
    agent_file = ZENOH_CONFIGS / "agent-remote.json5"

    def put_as(mode: str, payload: bytes, timeout: float, **settings: str) -> float | None:
        """A session of the agent's config in `mode` puts `payload` (None: refused, or not
        routed within `timeout` [s])."""
        try:
            session = open_session(agent_file, {"mode": mode, "connect/endpoints": [endpoint],
                                                **settings})
        except TransportError:
            return None  # refused at once (a client must reach its router)
        try:
            return routed_put(session, request_key(FLEET), payload, timeout)
        finally:
            session.close()

    try:
        took = []
        for mode in ("client", "peer"):
            payload = b"agent " + mode.encode()
            routed = put_as(mode, payload, 10.0)
            assert routed is not None, f"the agent ({mode}) found no route in 10 s"
            assert wait_until(lambda p=payload: p in got), mode
            took.append(routed)
        patience = max(0.5, 5 * max(took))
        for mode in ("client", "peer"):
            routed = put_as(mode, b"intruder " + mode.encode(), patience,
                            **{"transport/auth/usrpwd/password": "wrong"})
            assert routed is None, f"an intruder ({mode}) was routed in {routed:.3f} s"
        # and the route still works: what an intruder put before this did not arrive
        assert put_as("client", b"agent again", 10.0) is not None
        assert wait_until(lambda: b"agent again" in got)
        assert got == [b"agent client", b"agent peer", b"agent again"]
    finally:
        sub.undeclare()
        router.close()


async def test_the_station_with_planners_zenoh_waits_for_external_agents() -> None:
    import asyncio
    from dataclasses import replace

    from gcs.config.station import StationConfig
    from gcs.planning.backends import default_planner
    from planner.scenarios.scenario import parse_scenario

    scenario = parse_scenario({
        "name": "pair", "duration": 2.0,
        "planner": {"horizon": 10, "dt": 0.1, "replan_period": 0.5},
        "drones": [{"start": [0.0, 0.0, 1.0], "goal": [1.0, 0.0, 1.0]},
                   {"start": [0.0, 1.0, 1.0], "goal": [1.0, 1.0, 1.0]}],
    })
    endpoint = f"tcp/{HOST}:{free_tcp_port()}"
    station = replace(StationConfig(), planners="zenoh", planners_listen=endpoint)
    planner = default_planner(scenario, station, FLEET)
    starting = asyncio.create_task(planner.start())
    hosts = None
    try:
        await asyncio.sleep(0.5)
        assert not starting.done()  # no agent yet: it waits
        hosts = Hosts(endpoint, [[0, 1]])
        await asyncio.wait_for(starting, 10.0)
        starts = scenario.starts()
        request = ReplanRequest(0, 0.0, starts, np.zeros_like(starts), scenario.goals(),
                                ~np.eye(2, dtype=bool))
        result = await planner.plan(request)
        assert all(p is not None for p in result.plans)
    finally:
        starting.cancel()
        if hosts is not None:
            hosts.close()
        await planner.close()


def test_agent_command_refuses_bad_arguments(capsys: pytest.CaptureFixture[str]) -> None:
    from gcs.cli.main import main

    assert main(["agent", "--fleet", "a/b", "--drones", "0"]) == 2
    assert "cannot be a zenoh key part" in capsys.readouterr().err
    assert main(["agent", "--fleet", "lab", "--drones", "x"]) == 2
    assert "expected indices such as 0,1,4 or 0-3" in capsys.readouterr().err
