"""Onboard execution's messages (gcs/onboard/messages.py) and how a companion's planner builds
the fleet's request from them (gcs/onboard/onboard_planner.py), on a real zenoh session in this
process (multicast scouting off: nothing leaves the machine)."""

from __future__ import annotations

import asyncio
import json
import math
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
from planner.protocol import wire
from planner.protocol.plan import Plan, ReplanRequest
from planner.protocol.zenoh_transport import alive_key, open_session, plan_key, state_key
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
        order=order, uncertainty=draw(st.floats(0.0, 5.0)),
        sent=draw(st.just(math.nan) | st.floats(0.0, 2e9)),
    )


@settings(max_examples=60, deadline=None)
@given(reports())
def test_reports_round_trip(report: DroneReport) -> None:
    back = decode_report(encode_report(report, FLEET), FLEET)
    for name in ("drone", "round_id", "t", "active", "link", "phase", "braking", "replans",
                 "deadline_misses", "order", "uncertainty"):
        assert getattr(back, name) == getattr(report, name), name
    assert back.sent == report.sent or math.isnan(back.sent) and math.isnan(report.sent)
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
    ({"uncertainty": -0.1}, "malformed", "uncertainty = -0.1"),
    ({"uncertainty": None}, "malformed", "uncertainty = None"),
    ({"sent": "noon"}, "malformed", "sent = 'noon'"),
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
                           np.array([0.6, 0.4, 0.0]), True, "offboard", uncertainty=0.25),
            2: DroneReport(2, k - 1, t0 - 1.0, np.array([9.0, 9.0, 9.0]), np.zeros(3),
                           np.array([0.0, 0.9, 0.0]), True, "offboard", flown=plan),
            3: DroneReport(3, k - 3, t0 - 3.0, np.array([0.0, 0.0, 0.2]), np.zeros(3),
                           np.array([0.0, 0.0, 1.0]), True, "offboard",
                           braking=SIMULATOR_HOLD),
        }
        session.put(state_key(FLEET, 3), encode_report(sent[3], FLEET))
        # drone 3's agent's plan of that round: off north at 1 m/s (which its report, made
        # before the round, cannot carry)
        off = Plan(3, k - 3, t0 - 3.0, 0.1, np.array([0.0, 0.0, 0.2]) + np.arange(31)[:, None]
                   * [0.1, 0.0, 0.0], np.tile([1.0, 0.0, 0.0], (31, 1)), np.zeros((30, 3)))
        session.put(plan_key(FLEET, 3), wire.encode_plan(wire.PlanReport(off, 0, 0.0), FLEET))
        session.put(plan_key(FLEET, 4), b"garbage")
        wait_until(lambda: 3 in planner.heard() and 3 in planner._round_plans
                   and planner.drops.total >= 1)
        clock.t += 2.0  # drone 3 goes silent
        for j in (1, 2):
            session.put(state_key(FLEET, j), encode_report(sent[j], FLEET))
        session.put(state_key(FLEET, 4), b"garbage")
        session.put(state_key(FLEET, 1), encode_report(replace(sent[1], drone=2), FLEET))
        wait_until(lambda: {1, 2} <= set(planner.heard()) and planner.drops.total >= 3
                   and 1 in planner._alive)
        assert planner.drops.total == 3 and 4 not in planner.heard(), planner.drops.counts
        wait_until(lambda: set(supervisor.reports()) == {1, 2, 3}
                   and supervisor.drops.total >= 2)  # its own subscriber, its own pace
        assert supervisor.drops.total == 2
        one = ReplanRequest(
            round_id=11, t0=t0, positions=np.array([[0.0, 0.5, 0.0]]),
            velocities=np.zeros((1, 3)), references=np.array([[1.0, 1.4, 0.0]]),
            adjacency=np.zeros((1, 1), bool), active=np.ones(1, bool),
        )
        planner.take_uncertainty(0.3)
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
    # each pair keeps both drones' position uncertainty on top (drone 2's report has none)
    assert own.uncertainty == 0.3
    np.testing.assert_allclose(request.pair_margins(0, [1, 2]), [0.55, 0.3])
    assert request.flown is not None and request.flown[2] is not None
    np.testing.assert_allclose(request.obstacles[0].positions[0], [0.0, 0.0, 0.2])
    # silent in flight: also wherever its failsafe may have taken it off its round's plan
    # (1 m/s from t0 until its next report was due, 0.32 s later, its delay, its braking:
    # up to 1.6 m), and along that plan to its end (3 m: a companion cut off flies it on),
    # never on the others' ways
    ahead = np.array([o.positions[0] for o in request.obstacles[1:]])
    assert len(ahead) > 10 and 2.9 < ahead[:, 0].max() <= 3.0, ahead
    assert np.abs(ahead[:, 1]).max() < 0.3, ahead
    np.testing.assert_allclose(ahead[:, 1:], np.tile([0.0, 0.2], (len(ahead), 1)),
                               atol=1e-9)
    # the complete graph among the drones whose agents are alive; the others are planned
    # around (their committed plans), never waited for
    assert request.adjacency[0, 1] and request.adjacency.sum() == 2



def test_a_companion_puts_its_rounds_report_again_once_the_rounds_plan_is_staged() -> None:
    """A round's report carries the plan flown before the round; once the companion's
    station has staged the round's plan, the report is put again, once, with it (a
    neighbour missing the next report plans with the plan the drone flies)."""
    from types import SimpleNamespace

    from gcs.onboard.companion import Companion

    def hovering(round_id: int, t0: float) -> Plan:
        return Plan(0, round_id, t0, 0.1, np.tile([[1.0, 0.3, 0.0]], (31, 1)),
                    np.zeros((31, 3)), np.zeros((30, 3)))

    put: list[DroneReport] = []
    staged = hovering(8, 4.8)
    planner = SimpleNamespace(last_own=None, publish=put.append)
    companion = object.__new__(Companion)
    companion.planner = planner  # type: ignore[assignment]
    companion.station = SimpleNamespace(fleet=SimpleNamespace(flown=lambda: (staged,)))  # type: ignore[assignment]
    companion.drone = 3
    companion._report_staged()
    assert put == []  # no round planned yet
    planner.last_own = DroneReport(3, 8, 4.8, np.zeros(3), np.zeros(3), np.ones(3), True,
                                   "offboard", flown=replace(hovering(7, 3.8), drone=3))
    companion._report_staged()
    companion._report_staged()
    assert len(put) == 1, put
    again = put[0]
    assert again.round_id == 8 and again.flown is not None
    assert (again.flown.round_id, again.flown.t0, again.flown.drone) == (8, 4.8, 3)


def test_a_companion_reports_outside_the_rounds_only_when_they_stall_in_flight() -> None:
    """A round -1 report (not planned) replaces its round's report at the others: they then
    plan round it as an obstacle and, cut off from the rest, do not expect it (a cut at 2.5 s
    went unnoticed: it was put between the warm-up and the first round, 3.4 s apart). So in
    flight one is put only when no round came for 2 replan periods from the start on."""
    from types import SimpleNamespace

    from virtual_time import VirtualClock, run_virtual

    from gcs.onboard.companion import Companion

    async def main(clock: VirtualClock) -> list[tuple[float, int]]:
        put: list[tuple[float, int]] = []
        planner = SimpleNamespace(rounds=1, last_own=None, link="", phase="", counters=(0, 0),
                                  braking=None,
                                  publish=lambda r: put.append((clock() - start, r.round_id)))
        station = SimpleNamespace(
            links=[SimpleNamespace(state=SimpleNamespace(value="offboard"), braking=None)],
            state="waiting", clock=clock, time=lambda: clock() - start - 4.0,
            state_of=lambda i: (np.zeros(3), np.zeros(3)),
            mission=SimpleNamespace(targets=lambda: [np.ones(3)]),
            log=SimpleNamespace(replans=0, deadline_misses=0),
            fleet=SimpleNamespace(flown=lambda: (None,)),
        )
        companion = object.__new__(Companion)
        companion.planner, companion.station = planner, station  # type: ignore[assignment]
        companion.drone, companion.order = 3, None
        companion.spec = SimpleNamespace(  # type: ignore[assignment]
            scenario=SimpleNamespace(planner=SimpleNamespace(replan_period=1.0)))
        start = clock()
        task = asyncio.ensure_future(companion._report())
        await asyncio.sleep(0.9)  # waiting for the order: reports
        station.state = "flying"  # its warm-up done, 3.1 s before the start (t = 4 s)
        await asyncio.sleep(4.1)
        planner.rounds = 2  # the first round, at 5 s; then none
        await asyncio.sleep(3.5)
        task.cancel()
        await asyncio.gather(task, return_exceptions=True)
        return put

    put = run_virtual(main)
    assert all(r == -1 for _, r in put)
    times = [t for t, _ in put]
    assert times[0] == 0.0 and max(t for t in times if t < 7.0) < 1.0, times  # not in flight
    assert min(t for t in times if t > 1.0) > 7.0, times  # its rounds stalled: 2 s after 5 s
