"""Setpoints: plan + feedback -> attitude + normalised thrust."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from flightmath.attitude import GRAVITY, Attitude, acceleration_from_attitude
from gcs.streaming.setpoints import (
    FeedbackGains,
    HoverThrustEstimator,
    compute_setpoint,
    setpoint_from_acceleration,
    tracking_acceleration,
)
from planner.protocol.plan import Plan


def straight_plan(a: float = 0.5, n: int = 10, dt: float = 0.1) -> Plan:
    """Constant acceleration `a` [m/s^2] north from rest at the origin."""
    t = np.arange(n + 1) * dt
    pos = np.zeros((n + 1, 3))
    pos[:, 0] = 0.5 * a * t * t
    vel = np.zeros((n + 1, 3))
    vel[:, 0] = a * t
    acc = np.zeros((n, 3))
    acc[:, 0] = a
    return Plan(0, 0, 0.0, dt, pos, vel, acc)


def test_hover_at_rest_on_the_plan_is_hover_thrust() -> None:
    sp = compute_setpoint(None, 0.0, np.zeros(3), np.zeros(3), 0.42, FeedbackGains())
    assert math.isclose(sp.thrust, 0.42)
    assert sp.roll == 0.0 and sp.pitch == 0.0


def test_on_the_plan_the_command_is_the_planned_acceleration() -> None:
    plan = straight_plan()
    p, v, _ = plan.sample(0.35)
    sp = compute_setpoint(plan, 0.35, p, v, 0.5, FeedbackGains())
    assert np.allclose(sp.acceleration, [0.5, 0.0, 0.0])
    # North acceleration at yaw 0 is nose down: negative pitch, tan(-pitch) = a / g.
    assert math.isclose(math.tan(-sp.pitch), 0.5 / GRAVITY, rel_tol=1e-9)
    assert math.isclose(sp.thrust, 0.5 * math.hypot(0.5, GRAVITY) / GRAVITY, rel_tol=1e-9)


def test_a_state_measured_earlier_is_compared_with_the_plan_then() -> None:
    """A vehicle on its plan, measured 30 ms ago at 1.7 m/s: no error, no feedback (compared
    with the plan of now it would read 5 cm behind and be pushed on)."""
    plan = straight_plan(a=2.0)
    p, v, _ = plan.sample(0.82)
    sp = compute_setpoint(plan, 0.85, p, v, 0.5, FeedbackGains(), sampled=0.82)
    assert np.allclose(sp.acceleration, [2.0, 0.0, 0.0])
    assert np.allclose(sp.reference, p)
    late = compute_setpoint(plan, 0.85, p, v, 0.5, FeedbackGains())
    assert np.linalg.norm(late.reference - p) > 0.045 and late.acceleration[0] > 2.3


def test_feedback_pulls_towards_the_reference() -> None:
    gains = FeedbackGains(kp=2.0, kd=1.0, max_acc=10.0)
    a = tracking_acceleration(
        np.zeros(3), np.zeros(3), np.zeros(3), np.array([0.1, -0.2, 0.3]), np.zeros(3), gains
    )
    assert np.allclose(a, [-0.2, 0.4, -0.6])
    a = tracking_acceleration(
        np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), np.array([1.0, 0.0, 0.0]), gains
    )
    assert np.allclose(a, [-1.0, 0.0, 0.0])


def test_clipping_per_axis() -> None:
    gains = FeedbackGains(kp=100.0, kd=0.0, max_acc=2.0)
    a = tracking_acceleration(
        np.array([10.0, -10.0, 0.001]), np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), gains
    )
    assert np.allclose(a, [2.0, -2.0, 0.1])


@given(
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-3, 3),
    st.floats(-math.pi, math.pi),
    st.floats(0.2, 0.6),  # so that |a + g| <= g / hover: no thrust saturation
)
def test_setpoint_reproduces_the_acceleration(
    ax: float, ay: float, az: float, yaw: float, hover: float
) -> None:
    gains = FeedbackGains(max_tilt=math.radians(60))
    sp = setpoint_from_acceleration(0.0, np.array([ax, ay, az]), np.zeros(3), hover, gains, yaw)
    assert 0.0 <= sp.thrust <= 1.0
    specific = sp.thrust * GRAVITY / hover  # what the vehicle makes of the normalised thrust
    a = acceleration_from_attitude(Attitude(sp.roll, sp.pitch, sp.yaw, specific))
    assert np.allclose(a, [ax, ay, az], atol=1e-9)


def test_tilt_and_thrust_limits() -> None:
    gains = FeedbackGains(max_acc=100.0, max_tilt=math.radians(20))
    sp = setpoint_from_acceleration(0.0, np.array([50.0, 0.0, 50.0]), np.zeros(3), 0.5, gains)
    assert sp.pitch == -math.radians(20)
    assert sp.thrust == 1.0
    sp = setpoint_from_acceleration(0.0, np.array([0.0, 0.0, -50.0]), np.zeros(3), 0.5, gains)
    assert 0.0 <= sp.thrust < 0.01


def test_hover_thrust_estimator_converges_on_a_simulated_plant() -> None:
    true_hover, guess = 0.6, 0.5
    est = HoverThrustEstimator(guess, tau=0.5, delay=0.0)
    rng = np.random.default_rng(3)
    v = np.zeros(3)
    dt = 0.02
    for k in range(500):
        t = k * dt
        u = est.value + 0.01 * rng.standard_normal()  # command what we believe is hover
        est.command(t, u)
        a_up = GRAVITY * u / true_hover - GRAVITY
        v = v + np.array([0.0, 0.0, a_up]) * dt
        est.observe(t + dt, v)
    assert abs(est.value - true_hover) < 0.01


@given(
    st.lists(st.floats(0.0, 10.0), min_size=0, max_size=450).map(sorted),
    st.floats(-1.0, 11.0),
)
def test_the_estimators_find_the_last_command_sent_by_a_time(times, t) -> None:
    """What the estimators match an observation with: the last of the kept commands sent at
    or before t, as a scan would find it (the oldest half is dropped past 200)."""
    from gcs.streaming.setpoints import _Commands

    commands = _Commands()
    kept: list[tuple[float, int]] = []
    for k, tc in enumerate(times):
        commands.add(tc, k)
        kept.append((tc, k))
        if len(kept) > _Commands.KEEP:
            del kept[: _Commands.KEEP // 2]
    scan = None
    for tc, k in kept:
        if tc > t:
            break
        scan = k
    assert commands.at(t) == scan


def test_a_setpoint_produces_its_acceleration_after_the_tilt_clip() -> None:
    """What the disturbance observer is told was sent: the commanded acceleration where the
    attitude holds it; where the tilt is clipped, the thrust along the clipped tilt (the
    clip keeps the thrust, so the vehicle also climbs)."""
    gains = FeedbackGains(max_tilt=math.radians(20.0))
    a = np.array([0.5, -0.3, 0.2])
    sp = setpoint_from_acceleration(0.0, a, np.zeros(3), 0.4, gains)
    assert np.allclose(sp.produces(0.4), a, atol=1e-9)
    steep = setpoint_from_acceleration(0.0, np.array([6.0, 0.0, 0.0]), np.zeros(3), 0.4, gains)
    produced = steep.produces(0.4)
    f, tilt = math.hypot(6.0, GRAVITY), math.radians(20.0)
    assert np.allclose(produced, [f * math.sin(tilt), 0.0, f * math.cos(tilt) - GRAVITY])
    assert produced[0] < 6.0 - 1.0


def stepped_plan(t0: float = 0.0, first: float = 1.0, then: float = -1.0) -> Plan:
    """Two steps of 0.1 s from rest: acceleration `first`, then `then` [m/s^2] north."""
    dt, a = 0.1, np.array([[first, 0.0, 0.0], [then, 0.0, 0.0]])
    vel = np.vstack([np.zeros(3), np.cumsum(a * dt, axis=0)])
    pos = np.vstack([np.zeros(3), np.cumsum(vel[:-1] * dt + 0.5 * a * dt * dt, axis=0)])
    return Plan(0, 0, t0, dt, pos, vel, a)


def test_the_plan_s_acceleration_is_commanded_the_lead_early() -> None:
    """At t = 0.07 s, 0.03 s before the plan's step from +1 to -1 m/s^2: on the plan, the
    command is the step's acceleration without a lead, the next one's with a lead of 0.06 s,
    and a staged plan's when that one has taken over by then."""
    plan = stepped_plan()
    p, v, _ = plan.sample(0.07)
    plain = compute_setpoint(plan, 0.07, p, v, 0.5, FeedbackGains())
    assert np.allclose(plain.acceleration, [1.0, 0.0, 0.0])
    led = FeedbackGains(lead=0.06)
    early = compute_setpoint(plan, 0.07, p, v, 0.5, led)
    assert np.allclose(early.acceleration, [-1.0, 0.0, 0.0])
    assert np.allclose(early.reference, p)  # the feedback is on the plan of now
    staged = stepped_plan(t0=0.1, first=2.0)
    ahead = compute_setpoint(plan, 0.07, p, v, 0.5, led, ahead=staged)
    assert np.allclose(ahead.acceleration, [2.0, 0.0, 0.0])
