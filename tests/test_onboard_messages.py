"""Onboard execution's messages (gcs/onboard/messages.py) and how a companion's planner builds
the fleet's request from them (gcs/onboard/onboard_planner.py), on a real zenoh session in this
process (multicast scouting off: nothing leaves the machine)."""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_wire import arrays, finite, plans, same

from gcs.onboard.messages import (
    DroneReport,
    MissionOrder,
    decode_order,
    decode_report,
    encode_order,
    encode_report,
)
from gcs.onboard.onboard_planner import OnboardPlanner
from gcs.onboard.supervisor import Supervisor
from planner.config import SIMULATOR_HOLD
from planner.exceptions import WireError
from planner.protocol.plan import Plan, ReplanRequest
from planner.protocol.zenoh_transport import alive_key, open_session, state_key
from planner.scenarios.scenario import load_scenario

FLEET = "lab"
SEED = "config/scenarios/seed_custom.toml"
vectors = arrays(3)


@st.composite
def reports(draw: st.DrawFn) -> DroneReport:
    drone = draw(st.integers(0, 300))
    order = draw(st.none() | st.builds(MissionOrder, finite, st.sampled_from(["fly", "hold",
                                                                              "land"]),
                                       st.integers(0, 10**6)))
    return DroneReport(
        drone=drone, round_id=draw(st.integers(-1, 10**6)), t=draw(finite),
        position=draw(vectors), velocity=draw(vectors), reference=draw(vectors),
        active=draw(st.booleans()), link=draw(st.sampled_from(["offboard", "hold", "lost"])),
        phase=draw(st.sampled_from(["waiting", "flying", "done"])),
        flown=draw(st.none() | plans(drone=drone)),
        braking=draw(st.sampled_from([None, SIMULATOR_HOLD])),
        replans=draw(st.integers(0, 10**6)), deadline_misses=draw(st.integers(0, 10**6)),
        order=order,
    )


@settings(max_examples=60, deadline=None)
@given(reports())
def test_reports_round_trip(report: DroneReport) -> None:
    back = decode_report(encode_report(report, FLEET), FLEET)
    for name in ("drone", "round_id", "t", "active", "link", "phase", "braking", "replans",
                 "deadline_misses", "order"):
        assert getattr(back, name) == getattr(report, name), name
    for name in ("position", "velocity", "reference"):
        np.testing.assert_array_equal(getattr(back, name), getattr(report, name))
    if report.flown is None:
        assert back.flown is None
    else:
        assert back.flown is not None
        same(report.flown, back.flown)


def good() -> dict[str, object]:
    report = DroneReport(2, 5, 3.0, np.zeros(3), np.zeros(3), np.ones(3), True, "offboard")
    head, _, _ = encode_report(report, FLEET).partition(b"\0")
    return json.loads(head)


@pytest.mark.parametrize(("change", "reason", "says"), [
    ({"v": 9}, "version", "version 9"),
    ({"fleet": "other"}, "fleet", "'other'"),
    ({"position": [0, 0]}, "malformed", "list of 3"),
    ({"velocity": [0, "x", 0]}, "malformed", "velocity"),
    ({"t": None}, "malformed", "t = None"),
    ({"round": -2}, "malformed", "round = -2"),
    ({"active": 1}, "malformed", "active = 1"),
    ({"braking": [1, 2]}, "malformed", "list of 5"),
    ({"order": [0.0, "dance", 1]}, "malformed", "order"),
])
def test_a_bad_report_is_refused_naming_its_key(change: dict[str, object], reason: str,
                                                says: str) -> None:
    data = json.dumps({**good(), **change}).encode() + b"\0"
    with pytest.raises(WireError, match=says) as e:
        decode_report(data, FLEET)
    assert e.value.reason == reason


def test_garbage_and_truncated_plans_are_refused() -> None:
    for data in (b"", b"\xff\xfe\0", b"[1, 2]\0", json.dumps(good()).encode()):
        with pytest.raises(WireError):
            decode_report(data, FLEET)
    plan = Plan(2, 1, 0.0, 0.1, np.zeros((5, 3)), np.zeros((5, 3)), np.zeros((4, 3)))
    whole = encode_report(DroneReport(2, 5, 3.0, np.zeros(3), np.zeros(3), np.ones(3), True,
                                      "offboard", flown=plan), FLEET)
    with pytest.raises(WireError):
        decode_report(whole[:-7], FLEET)
    other = encode_report(DroneReport(3, 5, 3.0, np.zeros(3), np.zeros(3), np.ones(3), True,
                                      "offboard", flown=plan), FLEET)
    with pytest.raises(WireError, match="drone 3's report carries drone 2's plan"):
        decode_report(other, FLEET)


def test_orders_round_trip_and_bad_ones_are_refused() -> None:
    order = MissionOrder(1.798e9, "land", 4)
    assert decode_order(encode_order(order, FLEET), FLEET) == order
    for text in ('{"v": 1, "fleet": "lab", "epoch": 1.0, "mode": "jump", "seq": 0}',
                 '{"v": 1, "fleet": "lab", "epoch": "now", "mode": "fly", "seq": 0}',
                 '{"v": 1, "fleet": "x", "epoch": 1.0, "mode": "fly", "seq": 0}', "[]", "{"):
        with pytest.raises(WireError):
            decode_order(text.encode(), FLEET)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


@pytest.fixture
def session():
    s = open_session()
    yield s
    s.close()


def wait_until(predicate, timeout: float = 10.0) -> None:
    for _ in range(int(timeout / 0.01)):
        if predicate():
            return
        time.sleep(0.01)
    raise AssertionError("timed out")


def test_the_fleet_request_from_the_reports(session) -> None:
    """Drone 0's companion plans round k with: drone 1 as reported this round, a neighbour
    (its agent is alive); drone 2 where the plan it flies has it at t0 (its report is of an
    older round), planned around (no agent); drone 3 as an obstacle (silent beyond
    lost_timeout); drone 4 out of the round (never heard). Garbage on the state keys is
    dropped and counted, never taken."""
    scenario = load_scenario(SEED)
    clock = Clock()
    planner = OnboardPlanner(session, FLEET, 0, scenario, scenario.planner, 0.8, 1.5, 1.0,
                             clock=clock)
    supervisor = Supervisor(session, FLEET, 5)
    token = session.liveliness().declare_token(alive_key(FLEET, 1))
    try:
        k, t0 = 7, 3.8
        plan = Plan(2, 6, 2.8, 0.1, np.tile([[1.0, 0.3, 0.0]], (31, 1)),
                    np.zeros((31, 3)), np.zeros((30, 3)))
        plan = replace(plan, positions=plan.positions + np.arange(31)[:, None] * [0.01, 0, 0])
        sent = {
            1: DroneReport(1, k, t0, np.array([0.3, 0.9, 0.0]), np.array([0.1, 0, 0]),
                           np.array([0.6, 0.4, 0.0]), True, "offboard"),
            2: DroneReport(2, k - 1, t0 - 1.0, np.array([9.0, 9.0, 9.0]), np.zeros(3),
                           np.array([0.0, 0.9, 0.0]), True, "offboard", flown=plan),
            3: DroneReport(3, k - 3, t0 - 3.0, np.array([0.0, 0.0, 0.2]), np.zeros(3),
                           np.array([0.0, 0.0, 1.0]), True, "offboard"),
        }
        session.put(state_key(FLEET, 3), encode_report(sent[3], FLEET))
        wait_until(lambda: 3 in planner.heard())
        clock.t += 2.0  # drone 3 goes silent
        for j in (1, 2):
            session.put(state_key(FLEET, j), encode_report(sent[j], FLEET))
        session.put(state_key(FLEET, 4), b"garbage")
        session.put(state_key(FLEET, 1), encode_report(replace(sent[1], drone=2), FLEET))
        wait_until(lambda: {1, 2} <= set(planner.heard()) and planner.drops.total >= 2
                   and 1 in planner._alive)
        assert planner.drops.total == 2 and 4 not in planner.heard(), planner.drops.counts
        wait_until(lambda: set(supervisor.reports()) == {1, 2, 3}
                   and supervisor.drops.total >= 2)  # its own subscriber, its own pace
        assert supervisor.drops.total == 2
        one = ReplanRequest(
            round_id=11, t0=t0, positions=np.array([[0.0, 0.5, 0.0]]),
            velocities=np.zeros((1, 3)), references=np.array([[1.0, 1.4, 0.0]]),
            adjacency=np.zeros((1, 1), bool), active=np.ones(1, bool),
        )
        own = planner._own_report(one, k)
        # as received: drone 3's report 3 s ago, the others' now
        heard = {j: (r, clock.t - (3.0 if j == 3 else 0.0)) for j, r in planner.heard().items()}
        request = planner._fleet_request(one, k, own, heard)
    finally:
        token.undeclare()
        planner.close_blocking()
        asyncio.run(supervisor.close())
    assert request.round_id == k and request.t0 == t0
    np.testing.assert_array_equal(request.positions[0], [0.0, 0.5, 0.0])
    np.testing.assert_array_equal(request.positions[1], [0.3, 0.9, 0.0])
    np.testing.assert_allclose(request.positions[2], plan.sample(t0)[0])
    np.testing.assert_array_equal(request.references[1], [0.6, 0.4, 0.0])
    assert request.active.tolist() == [True, True, True, False, False], (heard, planner._alive)
    assert request.flown is not None and request.flown[2] is not None
    assert len(request.obstacles) == 1
    np.testing.assert_allclose(request.obstacles[0].positions[0], [0.0, 0.0, 0.2])
    # the complete graph among the drones whose agents are alive; the others are planned
    # around (their committed plans), never waited for
    assert request.adjacency[0, 1] and request.adjacency.sum() == 2


def test_a_silent_drone_is_an_obstacle_wherever_its_failsafe_may_have_taken_it() -> None:
    """Its companion went silent after its report at t = 2 s, its vehicle accelerating
    north on its plan: the vehicle flew that plan up to some moment before the next report
    was due, then held its acceleration for the envelope's delay and braked. Wherever in
    that second it went silent, where it stops is among the obstacle points; the last
    reported position too (a companion killed while its vehicle accelerated: it stopped 1 m
    on, and a neighbour planning round its last report flew within 0.33 m of it)."""
    from gcs.onboard.onboard_planner import SILENT_STEP, silent_braking
    from planner.safety.braking import nominal

    n, dt = 30, 0.1
    t = np.arange(n + 1) * dt
    accel = np.zeros((n, 3))
    accel[:, 0] = 1.2
    positions = np.zeros((n + 1, 3))
    positions[:, 0] = 0.6 * t * t
    velocities = np.zeros((n + 1, 3))
    velocities[:, 0] = 1.2 * t
    plan = Plan(2, 3, 2.0, dt, positions, velocities, accel)
    report = DroneReport(2, 3, 2.0, np.zeros(3), np.zeros(3), np.ones(3), True, "offboard",
                         flown=plan)
    obstacles = silent_braking(report, SIMULATOR_HOLD, 1.0, 40, dt)
    points = np.array([o.positions[0] for o in obstacles])
    assert all(np.ptp(o.positions, axis=0).max() == 0.0 for o in obstacles)  # static
    for silent in (2.0, 2.37, 2.81, 3.0):
        p, v, a = plan.sample(silent)
        stop = nominal(SIMULATOR_HOLD, p, v, a, np.array([20.0]))[0]
        assert stop[0] > 0.5  # it went on well past its last report
        assert np.linalg.norm(points - stop, axis=1).min() <= SILENT_STEP + 0.1, silent
    assert np.linalg.norm(points, axis=1).min() == 0.0
    # a silent drone with no plan: only its last state (the caller's obstacle)
    assert silent_braking(replace(report, flown=None), SIMULATOR_HOLD, 1.0, 40, dt) == []
