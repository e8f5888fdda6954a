"""Constraint normals and separation schedules: the seed's failure modes fixed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from planner.admm.linearisation import (
    MAX_TURN,
    full_effort,
    pair_normals,
    separation_floor,
    separation_schedule,
    unavoidable,
    widened_floor,
    widened_schedule,
)


def test_crossing_linearisation_points_do_not_flip_the_normal() -> None:
    # Straight lines through each other, just off centre: d_bar goes from +x to -x.
    s = np.linspace(1.0, -1.0, 30)
    d_bar = np.zeros((1, 30, 3))
    d_bar[0, :, 0] = s
    d_bar[0, :, 1] = 1e-3
    naive = d_bar / np.linalg.norm(d_bar, axis=-1, keepdims=True)  # the seed's normals
    naive_cos = np.sum(naive[0, 1:] * naive[0, :-1], axis=-1)
    assert naive_cos.min() < -0.9  # the seed's normal flips in one step: the data is a crossing
    eta = pair_normals(d_bar, d_bar[:, 0], tilt=0.0)
    cos = np.sum(eta[0, 1:] * eta[0, :-1], axis=-1)
    assert (cos >= np.cos(MAX_TURN) - 1e-9).all()
    np.testing.assert_allclose(eta[0, 0], naive[0, 0])  # from the measured side
    np.testing.assert_allclose(np.linalg.norm(eta, axis=-1), 1.0)


def test_normals_never_ask_more_than_the_pair_can_reach() -> None:
    # The same crossing, drones at rest 2 m apart: the walked normals turn through 180
    # degrees within the horizon, asking them to swap sides in a second. Limited, each normal
    # is one whose half-space the relative position can reach by its step.
    from planner.admm.linearisation import reachable_turn

    s = np.linspace(2.0, -2.0, 31)
    d_bar = np.zeros((1, 31, 3))
    d_bar[0, :, 0] = s
    d_bar[0, :, 1] = 1e-3
    d0, v_rel, delta, a_rel, dt = d_bar[:, 0], np.zeros((1, 3)), 0.43, 2.0, 0.1
    free = pair_normals(d_bar, d0, tilt=0.0)
    assert np.sum(free[0, -1] * free[0, 0]) < -0.9
    limit = reachable_turn(d0, v_rel, delta, a_rel, dt, 31)
    assert limit[0, 0] == pytest.approx(np.arccos(delta / 2.0))  # what r0 itself satisfies
    assert (np.diff(limit[0]) >= 0).all()
    eta = pair_normals(d_bar, d0, tilt=0.0, limit=limit)
    t = np.arange(31) * dt
    reach = 0.5 * a_rel * t * t  # the most the relative position moves by step k [m]
    assert (eta[0] @ d0[0] >= delta - reach - 1e-9).all()
    np.testing.assert_allclose(np.linalg.norm(eta, axis=-1), 1.0)
    # where the limit does not bind, the walked normal is kept
    kept = np.arccos(np.clip(free[0] @ free[0, 0], -1, 1)) <= limit[0]
    np.testing.assert_allclose(eta[0, kept], free[0, kept])


def test_coincident_points_give_finite_normals() -> None:
    d_bar = np.zeros((2, 10, 3))
    eta = pair_normals(d_bar, np.zeros((2, 3)), tilt=0.25)
    assert np.isfinite(eta).all()
    np.testing.assert_allclose(np.linalg.norm(eta, axis=-1), 1.0)


vectors = st.lists(st.floats(-3, 3, allow_nan=False), min_size=3, max_size=3)


@settings(max_examples=40, deadline=None)
@given(start=vectors, goal_a=vectors, goal_b=vectors, velocity=vectors, tilt=st.floats(0, 0.5))
def test_both_drones_of_a_pair_agree(start, goal_a, goal_b, velocity, tilt) -> None:
    """The two agents of a pair, each computing from its own side, hold one constraint:
    eta_ji = -eta_ij and delta_ji = delta_ij, whatever the states and the tilt."""
    from planner_problems import request, small_config

    from planner.agents.fleet import FleetPlanner

    p_b = np.array(start) * 0.3 + [0.6, 0.0, 0.0]
    req = request([[0.0, 0.0, 0.0], p_b.tolist()], [goal_a, goal_b],
                  velocities=[[0.0, 0.0, 0.0], velocity])
    fleet = FleetPlanner(small_config(tilt=tilt, max_iterations=1))
    fleet.plan(req)
    a, b = fleet.agents[0], fleet.agents[1]
    assert (a.coupled == [1]) == (b.coupled == [0])  # coupled from both sides, or neither
    np.testing.assert_array_equal(a.eta, -b.eta)
    np.testing.assert_array_equal(a.delta, b.delta)
    np.testing.assert_allclose(np.linalg.norm(a.eta, axis=-1), 1.0, atol=1e-9)


def test_tilt_turns_the_normal_to_the_right() -> None:
    d = np.zeros((1, 2, 3))
    d[0, :, 0] = 1.0  # the other drone is to the south
    eta = pair_normals(d, d[:, 0], tilt=0.3)
    assert eta[0, 1, 0] > 0.9 and abs(eta[0, 1, 1]) > 0.2


def test_close_start_schedule_is_reachable_and_reaches_delta() -> None:
    d0 = np.array([[0.2, 0.4, 0.0]])  # 0.447 m apart, delta 0.5
    eta0 = d0 / np.linalg.norm(d0)
    v = np.zeros((1, 3))
    relaxed = unavoidable(d0, v, 0.5, full_effort(d0, 1.0), 3.0)
    assert relaxed.tolist() == [True]
    sched = separation_schedule(d0, eta0, v, 0.53, 0.5, 1.0, 0.1, 30, relaxed)
    assert abs(sched[0, 0] - np.linalg.norm(d0)) < 1e-12
    assert sched[0, -1] == 0.53
    # Growth never exceeds what pushing apart at a_sep gives: s0 + a t^2 / 2.
    t = np.arange(31) * 0.1
    assert (sched[0] <= np.linalg.norm(d0) + 0.5 * t * t + 1e-12).all()
    floor = separation_floor(d0, eta0, v, 0.5, 1.0, 0.1, 30, relaxed)
    assert (floor <= sched[0, :-1] + 1e-12).all()


def test_approaching_unavoidable_pair_floor_dips_at_the_vertex_inside_a_step() -> None:
    d0 = np.array([[1.0, 0.0, 0.0]])
    v = np.array([[-1.05, 0.0, 0.0]])  # vertex at t = 1.05 s, between samples
    floor = separation_floor(d0, d0, v, 0.9, 1.0, 0.1, 30, np.array([True]))
    s_min = 1.0 - 1.05**2 / 2.0
    assert abs(floor.min() - s_min) < 1e-12


def test_only_unavoidable_pairs_are_relaxed() -> None:
    d0 = np.array([[1.5, 0.0, 0.0], [1.5, 0.0, 0.0], [0.3, 0.0, 0.0], [0.74, 0.0, 0.0]])
    v = np.array([[-2.0, 0.0, 0.0], [-4.0, 0.0, 0.0], [0.0, 0.0, 0.0], [-0.97, -1.0, 0.0]])
    # Both braking at 1 m/s^2 each: closing at 2 m/s stops in 1 m (avoidable), 4 m/s in 4 m
    # (not); the last pair slides past: coasting keeps 0.53 m, so it is avoidable although
    # its tilted projection would say it closes in (the reviewer's seed_close_start pair).
    relaxed = unavoidable(d0, v, 0.5, full_effort(d0, 1.0), 3.0)
    assert relaxed.tolist() == [False, True, True, False]
    eta0 = d0 / np.linalg.norm(d0, axis=1, keepdims=True)
    floor = separation_floor(d0, eta0, v, 0.4, 1.0, 0.1, 30, relaxed)
    assert (floor[0] == 0.4).all() and (floor[3] == 0.4).all()
    assert floor[1].min() < 0.4 and floor[2, 0] < 0.4


def test_full_effort_along_a_diagonal_uses_every_axis() -> None:
    d0 = np.array([[1.0, 1.0, 0.0], [0.0, 0.0, 2.0]])
    np.testing.assert_allclose(full_effort(d0, 1.0), [2 * np.sqrt(2), 2.0])
    np.testing.assert_allclose(full_effort(d0, 1.0, movers=1), [np.sqrt(2), 1.0])


vectors = hnp.arrays(np.float64, (3,), elements=st.floats(-3.0, 3.0))


@settings(max_examples=200, deadline=None)
@given(vectors, vectors, st.floats(0.0, 0.5))
def test_a_widened_separation_never_lowers_a_requirement(
    d0: np.ndarray, v_rel: np.ndarray, extra: float
) -> None:
    """Per-vehicle margins (ReplanRequest.margins) widen a pair's separation: its schedule and
    its floor are never below those without the widening, though a pair that can keep
    min_separation may be unable to keep the widened one (unavoidable against it, its plain
    schedule would dip below min_separation: 0.37 m against 0.4 for a lost vehicle 0.45 m
    away closing at 0.4 m/s with a margin of 0.2 m, the next test)."""
    assume(np.linalg.norm(d0) > 1e-3)
    delta, dt, n, a = 0.4, 0.1, 20, 2.0
    d, v = d0[None], v_rel[None]
    eta0 = d / np.linalg.norm(d)
    a_full = full_effort(d, a, movers=1)
    plain, _, base = widened_schedule(d, eta0, v, delta + 0.05, delta, np.zeros(1), 0.5 * a,
                                      a_full, dt, n)
    wide, relaxed, relaxed_base = widened_schedule(d, eta0, v, delta + 0.05, delta,
                                                   np.array([extra]), 0.5 * a, a_full, dt, n)
    assert (wide >= plain - 1e-12).all()
    assert (relaxed_base == base).all()
    floor = widened_floor(d, eta0, v, delta, np.zeros(1), 0.5 * a, dt, n, base, base)
    widened = widened_floor(d, eta0, v, delta, np.array([extra]), 0.5 * a, dt, n, relaxed,
                            relaxed_base)
    assert (widened >= floor - 1e-12).all()


def test_a_lost_vehicle_closing_in_keeps_min_separation_under_a_margin() -> None:
    d0, v_rel = np.array([[0.45, 0.0, 0.0]]), np.array([[-0.4, 0.0, 0.0]])
    eta0 = np.array([[1.0, 0.0, 0.0]])
    a_full = full_effort(d0, 2.0, movers=1)
    _, relaxed, base = widened_schedule(d0, eta0, v_rel, 0.45, 0.4, np.array([0.2]), 1.0,
                                        a_full, 0.1, 20)
    assert relaxed[0] and not base[0]  # it can keep 0.4, not 0.6
    floor = widened_floor(d0, eta0, v_rel, 0.4, np.array([0.2]), 1.0, 0.1, 20, relaxed, base)
    assert floor.min() >= 0.4 - 1e-12
    # the widened floor alone (as the planner had it) let it come to 0.37 m
    assert separation_floor(d0, eta0, v_rel, 0.6, 1.0, 0.1, 20, relaxed).min() < 0.38
