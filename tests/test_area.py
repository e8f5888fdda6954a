"""The flight area in the planner: the prediction's rows (planner/admm/area_rows.py) keep every
sample and every braking tail inside the area and within the speed limits; the certificate
(planner/safety/area.py) refuses a plan that leaves the area, even between two samples through a
thin obstacle; the centralised baseline has the same rows."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from planner_problems import request, small_config

from planner.admm.area_rows import area_rows
from planner.admm.area_solve import violations
from planner.admm.model import DoubleIntegrator
from planner.admm.prediction import build_prediction, solve_prediction
from planner.agents.fleet import FleetPlanner
from planner.baselines.centralised import build_centralised, solve_centralised
from planner.config import PlannerConfig
from planner.safety.candidates import braking_after
from planner.safety.certificate import Certifier
from planner.safety.commitment import CommittedMotions, Motion, braking_motion
from planner.world import BoxObstacle, CylinderObstacle, World, convex_polygon

OCTAGON = convex_polygon([[2.0 * math.cos(a), 2.0 * math.sin(a)]
                          for a in np.linspace(0, 2 * math.pi, 8, endpoint=False) + 0.3])
WORLD = World(floor=0.0, ceiling=3.0, fence=OCTAGON, max_speed_horizontal=1.2,
              max_speed_up=0.8, max_speed_down=0.6)


def fine(motion: Motion, dt: float, count: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """Positions and velocities of a zero-order-hold motion at `count` points per step."""
    s = np.arange(count) / count * dt
    p = (motion.positions[:-1, None] + motion.velocities[:-1, None] * s[None, :, None]
         + 0.5 * motion.accelerations[:, None] * (s * s)[None, :, None]).reshape(-1, 3)
    v = (motion.velocities[:-1, None] + motion.accelerations[:, None] * s[None, :, None])
    return np.vstack([p, motion.positions[-1:]]), np.vstack([v.reshape(-1, 3),
                                                             motion.velocities[-1:]])


def outside(world: World, p: np.ndarray, v: np.ndarray) -> float:
    """The worst excess [m] or [m/s] of positions and velocities over the world's limits."""
    return max(float(world.area_excess(p).max()),
               float((np.linalg.norm(v[:, :2], axis=1) - world.max_speed_horizontal).max()),
               float((v[:, 2] - world.max_speed_up).max()),
               float((-v[:, 2] - world.max_speed_down).max()))


coordinate = st.floats(-1.0, 1.0)


@settings(max_examples=60, deadline=None)
@given(
    p=st.tuples(coordinate, coordinate, st.floats(0.2, 2.8)),
    v=st.tuples(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-0.4, 0.4)),
    r=st.tuples(st.floats(-9, 9), st.floats(-9, 9), st.floats(-9, 9)),
    pull=st.floats(0.0, 200.0),
    max_acc=st.floats(0.6, 2.0),
)
def test_a_prediction_and_every_braking_tail_stay_inside(p, v, r, pull, max_acc) -> None:
    """From any state that can still stop inside, towards any reference (far outside too), and
    pulled by the ADMM's copies towards anywhere: every sample of the prediction, between
    samples too, and braking at max_acc from every one of its steps stay in the area and the
    speed limits."""
    cfg = PlannerConfig(max_acc=max_acc, world=WORLD, corridor=0.0)
    p0, v0 = np.array(p), np.array(v)
    stop = braking_motion(p0, v0, cfg)
    sp, sv = fine(stop, cfg.dt)
    if outside(WORLD, sp, sv) > -1e-3:
        return  # a state that cannot stop inside: no plan can keep it in
    rows = area_rows(cfg, WORLD, p0, v0)
    assert rows is not None
    qp = build_prediction(cfg, 1)
    copy = np.linspace(p0, np.array(r), cfg.horizon + 1)[1:]
    result = solve_prediction(qp, p0, v0, np.array(r), S=-pull * copy, area=rows)
    assert not violations(rows, result.positions, result.velocities)
    for k in range(0, cfg.horizon + 1, 3):
        motion = braking_after(p0, v0, result.u, k, cfg)
        fp, fv = fine(motion, cfg.dt)
        assert outside(WORLD, fp, fv) <= 1e-6, k


def test_the_corridor_holds_the_prediction() -> None:
    cfg = PlannerConfig(corridor=0.5)
    p0 = np.array([0.0, 0.0, 1.0])
    leg = (p0.copy(), np.array([4.0, 0.0, 1.0]))
    rows = area_rows(cfg, World(), p0, np.zeros(3), leg, 0.5)
    away = solve_prediction(build_prediction(cfg, 0), p0, np.zeros(3),
                            np.array([2.0, 3.0, 1.0]), area=rows)
    e = np.array([1.0, 0.0, 0.0])
    off = np.linalg.norm(away.positions - np.outer(away.positions @ e, e) - [0, 0, 1.0], axis=1)
    assert off.max() <= 0.5 * 1.17 and off.max() > 0.45  # pressed against its side


# --- the certificate -------------------------------------------------------------------------


def certify(world: World, plan: Motion, tail: Motion | None = None) -> float:
    """The margin of `plan` (N steps from its first state) for drone 0 alone in `world`."""
    cfg = PlannerConfig(world=world)
    if tail is None:
        tail = braking_motion(plan.positions[0], plan.velocities[0], cfg)
    committed = CommittedMotions({0: tail}, cfg)
    return Certifier(0, cfg, committed, [], None).margins(plan, {})[0]


def straight(p0: list[float], v: list[float], steps: int = 30, dt: float = 0.1) -> Motion:
    """Constant velocity v [m/s] from p0 for `steps` steps (the certificate brakes it after)."""
    k = np.arange(steps + 1)[:, None] * dt
    return Motion(np.asarray(p0) + k * np.asarray(v), np.repeat([v], steps + 1, axis=0),
                  np.zeros((steps, 3)))


def test_a_plan_that_leaves_the_area_is_not_certified() -> None:
    world = World(floor=0.0, ceiling=3.0, fence=OCTAGON, max_speed_horizontal=1.0)
    assert certify(world, straight([0, 0, 1], [0.3, 0, 0])) >= 0
    assert certify(world, straight([0, 0, 1], [0, 0, -0.5])) < 0  # through the floor
    assert certify(world, straight([0, 0, 1], [0, 0, 0.8])) < 0  # the ceiling
    assert certify(world, straight([0, 0, 1], [0.9, 0.0, 0.0])) < 0  # the fence
    speeding = DoubleIntegrator(0.1).simulate(np.array([0, -1.0, 1]), np.zeros(3),
                                              np.tile([0.0, 1.0, 0.0], (12, 1)))
    plan = Motion(*speeding, np.tile([0.0, 1.0, 0.0], (12, 1)))  # to 1.2 m/s, over 1.0
    assert certify(world, plan) < 0


def test_a_thin_obstacle_between_two_samples_fails() -> None:
    """At 2 m/s the samples are 0.2 m apart, on either side of a 2 cm wall and 9 cm clear of
    it: the samples alone pass, the motion between them does not."""
    wall = BoxObstacle((0.99, -1.0, 0.0), (1.01, 1.0, 2.0), margin=0.0)
    plan = straight([0.1, 0.0, 1.0], [2.0, 0.0, 0.0], steps=6)
    assert (wall.distance(plan.positions) > 0.08).all()
    assert certify(World(obstacles=(wall,)), plan) < 0
    beside = straight([0.1, 1.2, 1.0], [2.0, 0.0, 0.0], steps=6)
    assert certify(World(obstacles=(wall,)), beside) >= 0


def test_a_pole_is_kept_at_its_margin() -> None:
    pole = CylinderObstacle((1.0, 0.0), 0.1, margin=0.2)
    assert certify(World(obstacles=(pole,)), straight([0, 0.35, 1], [0.5, 0, 0])) >= 0
    assert certify(World(obstacles=(pole,)), straight([0, 0.25, 1], [0.5, 0, 0])) < 0


def test_a_tail_outside_allows_no_further_out() -> None:
    """A vehicle a tracking error put 5 cm below the floor may fly a plan that stays at most as
    far out (its committed tail's excess), not one that goes further."""
    world = World(floor=0.0)
    tail = straight([0, 0, -0.05], [0, 0, 0])
    assert certify(world, straight([0, 0, -0.04], [0.1, 0, 0]), tail) >= 0
    assert certify(world, straight([0, 0, -0.06], [0.1, 0, 0]), tail) < 0
    # an excess of one kind excuses no other: below the floor does not allow speeding
    fast = World(floor=0.0, max_speed_horizontal=0.05)
    assert certify(fast, straight([0, 0, -0.04], [0.1, 0, 0]), tail) < 0


# --- flights and the baseline ----------------------------------------------------------------


def test_a_fleet_round_keeps_the_floor_and_the_baseline_has_the_rows() -> None:
    """Two drones diving at a floor 0.4 m below, round a pole: the fleet's plans keep the
    floor through their braking tails, and the centralised optimum meets the same rows."""
    world = World(floor=0.6, obstacles=(CylinderObstacle((0.0, 0.0), 0.1, margin=0.2),))
    cfg = small_config(world=world, max_iterations=400, tolerance=1e-5)
    req = request([[-1.0, 0.05, 1.0], [1.0, -0.05, 1.0]], [[1.0, 0.05, 0.6], [-1.0, -0.05, 0.6]],
                  velocities=[[0.4, 0.0, -0.8], [-0.4, 0.0, -0.8]])
    fleet = FleetPlanner(cfg)
    plans = fleet.plan(req).plans
    for plan in plans:
        assert plan is not None and plan.certified
        motion = Motion(plan.positions, plan.velocities, plan.accelerations)
        p, _ = fine(motion.extended(3 * cfg.horizon, cfg.dt, cfg.max_acc), cfg.dt)
        assert p[:, 2].min() >= world.floor - 1e-9
        assert (world.obstacle_clearance(p) >= -1e-9).all()
    agents = fleet.agents
    qp = build_centralised(cfg, agents)
    assert qp.A.shape[0] > qp.separation_rows + 2 * 3 * 2 * cfg.horizon + 3 * 2 * cfg.horizon
    result = solve_centralised(qp, eps=1e-8)
    exact = DoubleIntegrator(cfg.dt, exact=True)
    for d, i in enumerate(qp.drones):
        p, v = exact.simulate(agents[i].p0, agents[i].v0, result.u[d])
        rows = agents[i].area
        assert rows is not None
        assert (rows.excess(p, v) <= 1e-5).all()


def test_the_world_reaches_agents_over_the_wire() -> None:
    from planner.protocol import wire

    cfg = dataclasses.replace(small_config(), world=WORLD, corridor=0.7)
    req = request([[0.0, 0.0, 1.0]], [[1.0, 0.0, 1.0]])
    data = wire.encode_request(wire.RequestEnvelope(req, cfg, 0.5), "f")
    assert wire.decode_request(data, "f").config == cfg
    old = bytearray(data)
    old[2] = 3  # a version 3 agent's request (no world): refused
    with pytest.raises(wire.WireError, match="version"):
        wire.decode_request(bytes(old), "f")
