"""The zenoh wire format: every message round-trips exactly; anything else is a WireError with
the reason the drop counters use."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from planner.config import SIMULATOR_HOLD, BrakingEnvelope, PlannerConfig
from planner.exceptions import WireError
from planner.protocol import wire, wire_frame, wire_messages
from planner.protocol.messages import Copies, Final, Hello, Trajectory
from planner.protocol.plan import Obstacle, Plan, ReplanRequest

FLEET = "lab"
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
ids = st.integers(0, 500)
rounds = st.integers(0, 2**32 - 1)


def arrays(*shape: int) -> st.SearchStrategy[np.ndarray]:
    return hnp.arrays(np.float64, shape, elements=finite)


@st.composite
def hellos(draw: st.DrawFn, n: int = 4) -> Hello:
    return Hello(draw(ids), draw(rounds), draw(arrays(3)), draw(arrays(3)),
                 draw(arrays(n + 1, 3)), draw(arrays(n + 1, 3)))


@st.composite
def trajectories(draw: st.DrawFn, n: int = 4) -> Trajectory:
    # Masks up to the largest drone id; 0 is legal (nobody known to have converged).
    entry = st.tuples(st.integers(0, 2**32 - 1), st.integers(0, 2**65535 - 1))
    return Trajectory(draw(ids), draw(rounds), draw(st.integers(0, 1000)), draw(arrays(n, 3)),
                      tuple(draw(st.lists(entry, max_size=6))))


@st.composite
def copies(draw: st.DrawFn, n: int = 4) -> Copies:
    receivers = tuple(sorted(draw(st.sets(ids, min_size=1, max_size=5))))
    k = len(receivers)
    return Copies(draw(ids), draw(rounds), draw(st.integers(0, 1000)), receivers,
                  draw(arrays(k, n, 3)), draw(arrays(k, n, 3)))


@st.composite
def finals(draw: st.DrawFn, n: int = 4) -> Final:
    return Final(draw(ids), draw(rounds), draw(arrays(n + 1, 3)), draw(arrays(n + 1, 3)),
                 draw(arrays(n, 3)))


@st.composite
def plans(draw: st.DrawFn, drone: int | None = None, n: int = 4) -> Plan:
    return Plan(
        draw(ids) if drone is None else drone, draw(rounds), draw(finite),
        draw(st.floats(1e-3, 1.0)), draw(arrays(n + 1, 3)), draw(arrays(n + 1, 3)),
        draw(arrays(n, 3)), draw(st.sampled_from(wire.CANDIDATES)), draw(st.booleans()),
        draw(st.integers(0, 1000)), draw(finite), draw(finite),
    )


def same(a: object, b: object) -> None:
    assert type(a) is type(b)
    for name, value in vars(a).items():
        other = getattr(b, name)
        if isinstance(value, np.ndarray):
            np.testing.assert_array_equal(value, other)
        else:
            assert value == other, name


@settings(max_examples=40, deadline=None)
@given(st.one_of(hellos(), trajectories(), copies(), finals()))
def test_admm_messages_round_trip(msg) -> None:
    same(wire_messages.decode(wire_messages.encode(msg, FLEET), FLEET, horizon=4), msg)


@settings(max_examples=30, deadline=None)
@given(copies())
def test_each_receiver_finds_its_own_row_of_copies(msg: Copies) -> None:
    data = wire_messages.encode(msg, FLEET)
    assert len(data) == 22 + 2 + 2 * len(msg.receivers) + len(msg.receivers) * 2 * 4 * 3 * 8
    got = wire_messages.decode(data, FLEET, horizon=4)
    assert isinstance(got, Copies)
    for k, j in enumerate(msg.receivers):
        row = got.row(j)
        assert row == k
        np.testing.assert_array_equal(got.w[row], msg.w[k])
        np.testing.assert_array_equal(got.lam[row], msg.lam[k])
    assert got.row(max(msg.receivers) + 1) is None
    some = got.only(msg.receivers[::2])  # what a lossy link lets through
    assert some.receivers == msg.receivers[::2]
    np.testing.assert_array_equal(some.w, msg.w[::2])


def test_bad_copies_are_refused() -> None:
    two = Copies(1, 7, 3, (2, 5), np.ones((2, 4, 3)), np.zeros((2, 4, 3)))
    data = wire_messages.encode(two, FLEET)
    assert reason(data, horizon=5) == "shape"
    assert reason(data[:-8]) == "shape"
    assert reason(data + b"\0" * 8) == "shape"
    assert reason(data[:-8] + struct.pack("<d", float("nan"))) == "nan"
    twice = bytearray(data)
    twice[24:28] = struct.pack("<HH", 2, 2)  # the receivers 2, 2: not unique
    assert reason(bytes(twice)) == "malformed"
    old = bytearray(data)
    old[2] = 1
    assert reason(bytes(old)) == "version"
    single = bytearray(data)
    single[3] = 3  # version 1's single COPY
    assert reason(bytes(single)) == "kind"
    with pytest.raises(WireError):  # receivers out of order
        wire_messages.encode(Copies(1, 7, 3, (5, 2), np.ones((2, 4, 3)), np.zeros((2, 4, 3))),
                             FLEET)


def test_bad_trajectories_are_refused() -> None:
    msg = Trajectory(3, 7, 2, np.ones((4, 3)), ((0, 0b1011), (1, 1 << 99)))
    data = wire_messages.encode(msg, FLEET)
    same(wire_messages.decode(data, FLEET), msg)
    body = wire_frame.HEADER.size + 4 * 3 * 8
    assert struct.unpack_from("<HH", data, body) == (2, 13)  # 100 drones' bits in 13 bytes
    assert reason(data[:-1]) == "shape"
    assert reason(data + b"\0") == "shape"
    longer = bytearray(data)
    longer[body:body + 4] = struct.pack("<HH", 3, 13)  # a third mask that is not there
    assert reason(bytes(longer)) == "shape"
    huge = bytearray(data)
    huge[body:body + 4] = struct.pack("<HH", 2, wire_messages.MAX_MASK_BYTES + 1)
    assert reason(bytes(huge)) == "shape"
    with pytest.raises(WireError, match="negative"):
        wire_messages.encode(Trajectory(3, 7, 2, np.ones((4, 3)), ((0, -1),)), FLEET)
    with pytest.raises(WireError, match="at most"):
        wire_messages.encode(Trajectory(3, 7, 2, np.ones((4, 3)), ((0, 1 << 65536),)), FLEET)


@settings(max_examples=25, deadline=None)
@given(plans(), st.integers(0, 10_000), st.floats(0.0, 10.0))
def test_plans_round_trip(plan: Plan, missing: int, iterating: float) -> None:
    data = wire.encode_plan(wire.PlanReport(plan, missing, iterating), FLEET)
    report = wire.decode_plan(data, FLEET)
    same(report.plan, plan)
    assert (report.missing, report.iterating) == (missing, iterating)


@st.composite
def requests(draw: st.DrawFn) -> ReplanRequest:
    m = draw(st.integers(1, 5))
    adj = draw(hnp.arrays(np.bool_, (m, m)))
    adj = (adj | adj.T) & ~np.eye(m, dtype=bool)
    flown = tuple(draw(st.one_of(st.none(), plans(drone=j))) for j in range(m))
    obstacles = tuple(Obstacle(draw(arrays(5, 3))) for _ in range(draw(st.integers(0, 2))))
    topology = draw(st.one_of(st.none(), st.tuples(
        st.tuples(*[st.integers(0, m - 1)] * m), st.tuples(*[st.integers(0, m - 1)] * m))))
    components, diameters = (None, None) if topology is None else topology
    braking = draw(st.one_of(st.none(), st.tuples(*[st.one_of(st.none(), envelopes())] * m)))
    margins = draw(st.one_of(st.none(), hnp.arrays(np.float64, (m,), elements=st.floats(0, 1))))
    return ReplanRequest(draw(rounds), draw(finite), draw(arrays(m, 3)), draw(arrays(m, 3)),
                         draw(arrays(m, 3)), adj, draw(hnp.arrays(np.bool_, (m,))), obstacles,
                         flown, draw(st.booleans()),
                         draw(st.one_of(st.none(), st.floats(0.0, 10.0))), components,
                         diameters, braking, margins)


@st.composite
def envelopes(draw: st.DrawFn) -> BrakingEnvelope:
    positive = st.floats(1e-3, 50.0)
    return BrakingEnvelope(draw(st.floats(0.0, 5.0)), draw(positive), draw(positive),
                           draw(positive), draw(st.floats(0.0, 2.0)))


@settings(max_examples=25, deadline=None)
@given(requests(), st.floats(0.0, 100.0))
def test_requests_round_trip(request: ReplanRequest, budget: float) -> None:
    config = PlannerConfig(horizon=4, replan_period=0.4, rho=12.5)
    got = wire.decode_request(wire.encode_request(wire.RequestEnvelope(request, config, budget),
                                                  FLEET), FLEET)
    assert got.config == config and got.budget == budget
    r = got.request
    for name in ("round_id", "t0", "independent", "iteration_budget", "components",
                 "diameters", "braking"):
        assert getattr(r, name) == getattr(request, name)
    for name in ("positions", "velocities", "references", "adjacency", "active"):
        np.testing.assert_array_equal(getattr(r, name), getattr(request, name))
    assert (r.margins is None) == (request.margins is None)
    if r.margins is not None:
        np.testing.assert_array_equal(r.margins, request.margins)
    assert len(r.obstacles) == len(request.obstacles)
    for a, b in zip(r.obstacles, request.obstacles, strict=True):
        same(a, b)  # by value: every predicted position
    assert r.flown is not None and request.flown is not None
    for a, b in zip(r.flown, request.flown, strict=True):
        assert (a is None) == (b is None)
        if a is not None:
            same(a, b)


def a_copy() -> Copies:
    return Copies(1, 7, 3, (2,), np.ones((1, 4, 3)), np.zeros((1, 4, 3)))


def reason(data: bytes, horizon: int | None = 4) -> str:
    with pytest.raises(WireError) as e:
        wire_messages.decode(data, FLEET, horizon)
    return e.value.reason


def test_other_versions_fleets_and_magic_are_refused() -> None:
    data = bytearray(wire_messages.encode(a_copy(), FLEET))
    other = bytearray(data)
    other[2] = wire_frame.VERSION + 1
    assert reason(bytes(other)) == "version"
    assert reason(wire_messages.encode(a_copy(), "other-fleet")) == "fleet"
    assert reason(b"XX" + bytes(data[2:])) == "magic"
    other = bytearray(data)
    other[3] = 99
    assert reason(bytes(other)) == "kind"


def test_wrong_shapes_truncation_and_nan_are_refused() -> None:
    data = wire_messages.encode(a_copy(), FLEET)
    assert reason(data, horizon=5) == "shape"  # another fleet's horizon
    assert reason(data[:-8]) == "shape"  # truncated
    assert reason(data + b"\0" * 8) == "shape"  # trailing bytes
    assert reason(data[:10]) == "shape"  # not even a header
    nan = data[:-8] + struct.pack("<d", float("nan"))
    assert reason(nan) == "nan"
    inf = Copies(1, 7, 3, (2,), np.full((1, 4, 3), np.inf), np.zeros((1, 4, 3)))
    assert reason(wire_messages.encode(inf, FLEET)) == "nan"


def test_the_header_is_22_bytes_and_arrays_are_float64() -> None:
    assert wire_frame.HEADER.size == 22
    assert len(wire_messages.encode(a_copy(), FLEET)) == 22 + 2 + 2 + 2 * 4 * 3 * 8


def a_request(braking: tuple[BrakingEnvelope | None, ...] | None) -> bytes:
    request = ReplanRequest(3, 1.0, np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 3)),
                            np.array([[False, True], [True, False]]), braking=braking)
    config = PlannerConfig(horizon=4, replan_period=0.4)
    return wire.encode_request(wire.RequestEnvelope(request, config, 1.0), FLEET)


def test_a_bad_braking_envelope_on_the_wire_is_refused() -> None:
    data = a_request((SIMULATOR_HOLD, None))
    assert wire.decode_request(data, FLEET).request.braking == (SIMULATOR_HOLD, None)
    # The first envelope's jerk (the fourth float of the first envelope) made negative: refused
    # as malformed, naming the drone; a flag of 2 too; and one envelope for two drones.
    start = len(data) - 1 - 5 * 8 - 1
    jerk = start + 1 + 3 * 8
    bad = data[:jerk] + struct.pack("<d", -1.0) + data[jerk + 8:]
    with pytest.raises(WireError, match="drone 0") as e:
        wire.decode_request(bad, FLEET)
    assert e.value.reason == "malformed"
    flag = data[:start] + b"\x02" + data[start + 1:]
    with pytest.raises(WireError) as e:
        wire.decode_request(flag, FLEET)
    assert e.value.reason == "malformed"
    with pytest.raises(WireError) as e:
        a_request((SIMULATOR_HOLD,))
    assert e.value.reason == "shape"


def test_a_negative_margin_on_the_wire_is_refused() -> None:
    request = ReplanRequest(3, 1.0, np.zeros((2, 3)), np.zeros((2, 3)), np.ones((2, 3)),
                            np.array([[False, True], [True, False]]),
                            margins=np.array([0.05, 0.0]))
    config = PlannerConfig(horizon=4, replan_period=0.4)
    data = wire.encode_request(wire.RequestEnvelope(request, config, 1.0), FLEET)
    got = wire.decode_request(data, FLEET).request.margins
    assert got is not None and list(got) == [0.05, 0.0]
    bad = data[:-16] + struct.pack("<d", -0.05) + data[-8:]
    with pytest.raises(WireError, match="negative margin") as e:
        wire.decode_request(bad, FLEET)
    assert e.value.reason == "malformed"
