"""A companion that hears none of the others plans nothing (gcs/onboard/onboard_planner.py):
the others cannot know a plan it makes without them, so its vehicle flies on the plan they
last heard, to rest. On two real zenoh sessions over loopback TCP: drone 0's companion, and
the rest of the fleet."""

from __future__ import annotations

import asyncio
import time

import numpy as np

from gcs.onboard.messages import DroneReport, encode_report
from gcs.onboard.onboard_planner import OnboardPlanner
from gcs.ports import free_tcp_port
from planner.protocol.plan import Plan, ReplanRequest
from planner.protocol.zenoh_transport import alive_key, open_session, state_key
from planner.scenarios.scenario import load_scenario

FLEET = "cut"
SEED = "config/scenarios/seed_custom.toml"


def wait_until(predicate, timeout: float = 10.0) -> None:
    for _ in range(int(timeout / 0.01)):  # bounded
        if predicate():
            return
        time.sleep(0.01)
    raise AssertionError("timed out")


def report(drone: int, k: int) -> DroneReport:
    return DroneReport(drone, k, k - 0.2, np.array([float(drone), 0.0, 0.0]), np.zeros(3),
                       np.array([float(drone), 2.0, 0.0]), True, "offboard")


def test_a_companion_that_hears_no_one_plans_nothing_until_it_hears_one() -> None:
    port = free_tcp_port()
    own = open_session(None, {"listen/endpoints": [f"tcp/127.0.0.1:{port}"]})
    rest = open_session(None, {"connect/endpoints": [f"tcp/127.0.0.1:{port}"]})
    scenario = load_scenario(SEED)
    planner = OnboardPlanner(own, FLEET, 0, scenario, scenario.planner, 0.8, 1.5, 1.0)
    token = rest.liveliness().declare_token(alive_key(FLEET, 1))
    closed = False
    try:
        asyncio.run(planner.start())
        t0 = 3.8
        k = planner.round_of(t0)
        for j in (1, 2):  # the last round they were heard in
            rest.put(state_key(FLEET, j), encode_report(report(j, k - 1), FLEET))
        wait_until(lambda: {1, 2} <= set(planner.heard()) and 1 in planner._alive)
        request = ReplanRequest(
            round_id=4, t0=t0, positions=np.zeros((1, 3)), velocities=np.zeros((1, 3)),
            references=np.array([[0.0, 2.0, 0.0]]), adjacency=np.zeros((1, 1), bool),
            active=np.ones(1, bool),
        )
        # cut off: drone 1's token is still here (it goes only with the link's lease)
        plans = planner.plan_blocking(request)
        assert plans.plans == (None,) and planner.isolated_rounds == 1
        # drone 1's companion killed: its token goes at once; this session still has its
        # peer, so the silence is theirs, not a cut: drone 0 plans (round them)
        token.undeclare()
        wait_until(lambda: 1 not in planner._alive)
        latest = dict(planner._latest)
        assert not planner._isolated(k, latest)
        # the link lost for good (the lease gone, tokens with it): cut off again
        rest.close()
        closed = True
        wait_until(lambda: not planner._connected())
        assert planner._isolated(k, latest)
        # one of them heard this round: not cut off
        latest[2] = (report(2, k), 0.0)
        assert not planner._isolated(k, latest)
        # nobody that plans was ever heard (a fleet of one, or the others holding): it plans
        held = {j: (DroneReport(j, k - 1, t0, np.zeros(3), np.zeros(3), np.zeros(3), False,
                                "hold"), 0.0) for j in (1, 2)}
        assert not planner._isolated(k, held)
    finally:
        planner.close_blocking()
        if not closed:
            rest.close()
        own.close()


def test_a_drone_not_heard_this_round_flies_its_agents_last_plan_and_its_report_s_is_kept_off(
) -> None:
    """Drone 2's report of round k is not in; its report of k - 1 says it flies plan P (of
    round k - 2), and its agent's plan Q of round k - 1 came later: it took Q over at round
    k - 1's t0 (unless Q came too late for its own station), so drone 0 plans with it on Q,
    and keeps off P as an obstacle too."""
    session = open_session()
    scenario = load_scenario(SEED)
    planner = OnboardPlanner(session, FLEET, 0, scenario, scenario.planner, 0.8, 1.5, 1.0)
    try:
        t0 = 3.8
        k = planner.round_of(t0)
        n = scenario.planner.horizon
        tau = np.arange(n + 1)[:, None] * 0.1
        old = Plan(2, k - 2, t0 - 2.0, 0.1, np.array([1.0, 0.3, 0.0]) + tau * [0.1, 0.0, 0.0],
                   np.tile([0.1, 0.0, 0.0], (n + 1, 1)), np.zeros((n, 3)))
        new = Plan(2, k - 1, t0 - 1.0, 0.1, np.array([1.0, 0.3, 0.0]) + tau * [0.0, 0.1, 0.0],
                   np.tile([0.0, 0.1, 0.0], (n + 1, 1)), np.zeros((n, 3)))
        planner._round_plans[2] = new
        planner._alive = {2}
        last = DroneReport(2, k - 1, t0 - 1.0, np.array([1.0, 0.3, 0.0]), np.zeros(3),
                           np.array([0.0, 0.9, 0.0]), True, "offboard", flown=old)
        one = ReplanRequest(
            round_id=4, t0=t0, positions=np.zeros((1, 3)), velocities=np.zeros((1, 3)),
            references=np.array([[0.0, 2.0, 0.0]]), adjacency=np.zeros((1, 1), bool),
            active=np.ones(1, bool),
        )
        own = planner._own_report(one, k)
        request = planner._fleet_request(one, k, own, {2: (last, planner.clock())})
    finally:
        planner.close_blocking()
        session.close()
    assert request.active[2] and request.flown is not None and request.flown[2] is new
    np.testing.assert_allclose(request.positions[2], new.sample(t0)[0])
    [kept_off] = request.obstacles
    np.testing.assert_allclose(kept_off.positions[0], old.sample(t0)[0])
    np.testing.assert_allclose(kept_off.positions[-1], old.sample(t0 + n * 0.1)[0])


def test_a_companions_agent_drops_rather_than_waits_on_a_dark_link() -> None:
    """A companion's ADMM messages and plans are put with zenoh's DROP congestion control:
    with BLOCK, a router's full queue to a companion whose link went dark held up everything
    it forwarded (tests/test_onboard_netns.py); `serve`'s agents, on the station's machine,
    still block."""
    import zenoh

    from planner.agents.host import AgentHost
    from planner.protocol.messages import Trajectory

    session = open_session(None, {})
    scenario = load_scenario(SEED)
    planner = OnboardPlanner(session, FLEET, 0, scenario, scenario.planner, 0.8, 1.5, 1.0)
    central = AgentHost(session, FLEET + "-central", [1])
    try:
        asyncio.run(planner.start())
        assert planner.host is not None
        for host, kind in ((planner.host, zenoh.CongestionControl.DROP),
                           (central, zenoh.CongestionControl.BLOCK)):
            assert all(p.congestion_control == kind for p in host._plans.values())
            sender = host.drones[0]
            n = scenario.planner.horizon
            host.transport.send(Trajectory(sender, 0, 0, np.zeros((n, 3)), ()), [sender + 1])
            puts = list(host.transport._publishers.values())
            assert len(puts) == 1 and puts[0].congestion_control == kind
    finally:
        central.close()
        planner.close_blocking()
        session.close()
