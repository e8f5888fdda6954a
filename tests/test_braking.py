"""The failsafe braking bounds (planner/safety/braking.py) contain every motion the model allows:
checked against a fine simulation of the jerk-limited braking (tests/failsafe_motion.py) that
shares none of the bounds' code."""

from __future__ import annotations

import numpy as np
import pytest
from failsafe_motion import H, brake, stop_1d
from hypothesis import example, given, settings
from hypothesis import strategies as st

from planner.admm.model import DoubleIntegrator
from planner.config import SIMULATOR_HOLD, BrakingEnvelope
from planner.exceptions import ConfigurationError
from planner.safety.braking import (
    nominal,
    outside,
    point_segment_distance,
    stop_reach,
    stop_state,
    switch_bound,
)
from planner.safety.commitment import Motion
from planner.safety.plan_envelope import plan_envelope

TOL = 3e-3
"""[m] The fine simulation's own error (its 0.5 ms steps: under 1.5 mm) and sampling."""

speeds = st.floats(-3.0, 3.0)
accels = st.floats(-2.5, 2.5)
decels = st.floats(0.5, 5.0)
jerks = st.floats(1.0, 10.0)


@st.composite
def envelopes(draw: st.DrawFn) -> BrakingEnvelope:
    return BrakingEnvelope(draw(st.floats(0.0, 1.0)), draw(decels), draw(decels), draw(jerks),
                           draw(st.sampled_from([0.0, 0.05])))


@settings(max_examples=8, deadline=None)
@given(st.lists(st.tuples(speeds, accels, decels), min_size=24, max_size=24), jerks)
def test_the_stop_is_the_fine_simulation_s(cases, jerk) -> None:
    v, a, A = (np.array(c) for c in zip(*cases))
    fine = stop_1d(v, a, A, jerk, 5.0)
    t = np.arange(fine.shape[0]) * H
    exact = stop_state(v[None], a[None], A[None], jerk, t[:, None])[0]
    assert np.abs(exact - fine).max() <= TOL


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 3.0), st.floats(0.0, 2.5), decels, jerks,
       st.floats(0.0, 0.5), st.floats(0.0, 0.5), st.floats(0.0, 0.5))
def test_the_reach_grows_with_speed_and_acceleration_and_shrinks_with_deceleration(
        v, a, A, J, dv, da, dA) -> None:
    base = float(stop_reach(v, a, A, J))
    assert float(stop_reach(v + dv, a, A, J)) >= base - 1e-12
    assert float(stop_reach(v, a + da, A, J)) >= base - 1e-12
    assert float(stop_reach(v, a, A + dA, J)) <= base + 1e-12


@settings(max_examples=8, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 3.0), accels, decels), min_size=24, max_size=24),
       jerks)
def test_the_reach_bounds_every_stop_ahead_and_behind(cases, jerk) -> None:
    v, a, A = (np.array(c) for c in zip(*cases))
    fine = stop_1d(v, a, A, jerk, 5.0)
    ahead = stop_reach(v, np.maximum(a, 0.0), A, jerk)
    behind = stop_reach(0.0, np.maximum(-a, 0.0), A, jerk)
    assert (fine.max(axis=0) <= ahead + TOL).all()
    assert (fine.min(axis=0) >= -behind - TOL).all()


@settings(max_examples=12, deadline=None)
@given(envelopes(), st.integers(0, 2**31 - 1), st.booleans())
def test_one_switch_s_braking_stays_in_its_bound(env, seed, back) -> None:
    rng = np.random.default_rng(seed)
    B = 12
    p, v = rng.uniform(-2, 2, (B, 3)), rng.uniform(-2, 2, (B, 3)) * rng.uniform(0, 1, (B, 1))
    a = rng.uniform(-1.5, 1.5, (B, 3)) * rng.integers(0, 2, (B, 3))  # some axes without
    x = brake(env, p, v, a, env.delay + 3.0, back_to_altitude=back)
    tau = np.arange(x.shape[0]) * H
    late = tau > env.delay
    for b in range(B):
        assert outside(env, p[b], v[b], a[b], tau, x[:, b]).max() <= TOL
        if not back:  # the model's motion is the fine simulation's (no return to altitude)
            assert np.abs(nominal(env, p[b], v[b], a[b], tau[::50]) - x[::50, b]).max() <= TOL
        start, end, radius = switch_bound(env, p[b], v[b], a[b])
        assert (point_segment_distance(x[late, b], start, end) <= radius + TOL).all()


def test_the_bound_is_tight_for_straight_horizontal_braking() -> None:
    env = SIMULATOR_HOLD
    v = np.array([1.5, 0.0, 0.0])
    start, end, radius = switch_bound(env, np.zeros(3), v, np.zeros(3))
    x = brake(env, np.zeros(3), v, np.zeros(3), 4.0)
    assert radius == pytest.approx(env.spread)
    assert end[0] == pytest.approx(x[-1, 0], abs=TOL)  # the stop is the capsule's end
    assert start[0] == pytest.approx(1.5 * env.delay)  # from the brake start, not before


def plan(seed: int, steps: int = 16, dt: float = 0.1) -> Motion:
    """A random zero-order-hold plan within the box, then braking to rest (as committed)."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.0, 1.0, (steps, 3)) * rng.uniform(0.0, 1.0, (1, 3))
    p, v = DoubleIntegrator(dt).simulate(rng.uniform(-1, 1, 3), rng.uniform(-1, 1, 3), u)
    return Motion(p, v, u).extended(steps + 40, dt, 1.0)


@settings(max_examples=5, deadline=None)
@example(6, BrakingEnvelope(1.0, 1.0, 1.0, 1.0, 0.0), False)  # found by CI: too short a run
@given(st.integers(0, 2**31 - 1), envelopes(), st.booleans())
def test_every_switch_of_a_plan_stays_in_the_plan_s_envelope(seed, env, back) -> None:
    dt = 0.1
    m = plan(seed, dt=dt)
    e = plan_envelope(m.positions, m.velocities, m.accelerations, dt, env)
    L = m.steps
    rng = np.random.default_rng(seed)
    t_s = rng.uniform(0.0, (L - 1) * dt, 24)
    k = (t_s // dt).astype(int)
    s = (t_s - k * dt)[:, None]
    p = m.positions[k] + m.velocities[k] * s + 0.5 * m.accelerations[k] * s * s
    v = m.velocities[k] + m.accelerations[k] * s
    # long enough for the slowest braking drawn to end (a jerk-limited stop from speed w at
    # deceleration A takes at most w / A + A / jerk; 3 s were short at 1 m/s^2 and 1 m/s^3)
    decel = min(env.horizontal_deceleration, env.vertical_deceleration)
    top = max(env.horizontal_deceleration, env.vertical_deceleration)
    w = float(np.abs(v).max()) + float(np.abs(m.accelerations).max()) * env.delay
    x = brake(env, p, v, m.accelerations[k], env.delay + w / decel + 2.0 * top / env.jerk + 1.0,
              back_to_altitude=back)
    t = t_s[None] + np.arange(x.shape[0])[:, None] * H  # (K, B)
    n = np.minimum((t / dt).astype(int), L - 1)
    held = t - t_s[None] <= env.delay
    # In its delay, each vehicle is in the tube of the step it is in ...
    tube = point_segment_distance(x, e.tube_start[n], e.tube_end[n]) - e.tube_radius[n]
    assert tube[held & (t < L * dt)].max(initial=-1.0) <= TOL
    # ... and after it, in its switch step's braking capsule, occupied by then, until its
    # last step; after that in its stop capsule (which it is in at its end too).
    cap = point_segment_distance(x, e.start[k][None], e.end[k][None]) - e.radius[k][None]
    stop = point_segment_distance(x, e.stop_start[k][None], e.stop_end[k][None]) \
        - e.stop_radius[k][None]
    braking = ~held & (n <= e.settled_from[k][None])
    assert cap[braking].max(initial=-1.0) <= TOL
    assert stop[~held & ~braking].max(initial=-1.0) <= TOL
    assert stop[-1].max() <= TOL
    first = np.minimum(e.active_from[k], L - 1)
    assert (np.where(held, L, n) >= first[None]).all()


def test_a_plan_is_in_its_own_tube() -> None:
    dt = 0.1
    m = plan(7, dt=dt)
    e = plan_envelope(m.positions, m.velocities, m.accelerations, dt, SIMULATOR_HOLD)
    for k in range(m.steps):
        s = np.linspace(0.0, dt, 21)[:, None]
        x = m.positions[k] + m.velocities[k] * s + 0.5 * m.accelerations[k] * s * s
        d = point_segment_distance(x, e.tube_start[k], e.tube_end[k])
        assert (d <= e.tube_radius[k] + 1e-9).all()


@pytest.mark.parametrize("field", ["delay", "spread"])
def test_a_negative_envelope_is_refused_naming_the_field(field) -> None:
    with pytest.raises(ConfigurationError, match=field):
        BrakingEnvelope(**{**vars(SIMULATOR_HOLD), field: -1.0})
