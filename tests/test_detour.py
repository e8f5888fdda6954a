"""A drone held by static obstacles goes round them (planner/agents/detour.py, issue 28).

The notch: two vertical cylinders whose margins touch, across the way of a drone that flies
alone (graph "none": the fuzz campaign's seed 38, drone 3, benchmarks/fuzz_flight_area.py).
Their half-spaces hold it at the notch's bottom: at f2e4865 it rests there 1.01 m short of its
goal for good (the flight is chaotic: the world rounded to mm gets past).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np
import pytest
from flight_area_cases import draw_params, make_case

from planner.agents import detour
from planner.agents.progress import Progress
from planner.config import PlannerConfig
from planner.mpc import fly_ideal
from planner.scenarios.scenario import parse_scenario
from planner.world import World

CYLINDERS = [  # the notch's two (seed 38's world, rounded to mm)
    {"kind": "cylinder", "centre": [-0.217, 0.21], "radius": 0.062, "bottom": -0.186,
     "top": 2.791, "margin": 0.248},
    {"kind": "cylinder", "centre": [0.267, 0.057], "radius": 0.075, "bottom": -0.864,
     "top": 1.846, "margin": 0.145},
]


def notch_case() -> dict[str, Any]:
    """The fuzz campaign's seed 38 with its drone 3 alone (graph "none": it flew as if alone
    there too)."""
    case = make_case(draw_params(np.random.default_rng(38), 38))
    doc = dict(case.doc)
    doc["drones"] = [doc["drones"][3]]
    return doc


def _world() -> World:
    return World.from_dict({"obstacles": CYLINDERS})


def test_a_drone_in_a_notch_between_two_obstacles_reaches_its_goal() -> None:
    logging.getLogger("planner").setLevel(logging.ERROR)
    scenario = parse_scenario(notch_case(), source="notch")
    flight = fly_ideal(scenario)
    error = np.linalg.norm(flight.positions[:, 0] - scenario.goals()[0], axis=-1)
    assert error[-1] < 0.05, error[-1]
    # and never within an obstacle's margin on the way (the flown samples, every 10 ms)
    clearance = scenario.planner.world.obstacle_clearance(flight.positions[:, 0])
    assert clearance.min() >= -1e-6


def test_the_detour_point_sees_the_goal_and_is_seen_from_the_drone() -> None:
    world = _world()
    p0, goal = np.array([0.07, 0.34, 1.4]), np.array([0.0, -1.0, 1.5])
    room = 0.13
    assert not detour.sees(world, p0, goal, room)  # the wall is in the way
    point = detour.detour_point(p0, goal, (np.array([0.0, 1.0, 1.5]), goal), 1.5, world, room)
    assert point is not None
    assert detour.sees(world, p0, point, room) and detour.sees(world, point, goal, room)
    assert float(world.obstacle_clearance(point)) >= room
    # inside the capsule round the leg, with the room to spare
    assert abs(float(point[0])) <= 1.5 - room


@pytest.mark.parametrize("room", [0.13, 0.5])
def test_a_line_of_sight_through_a_margin_is_not_one(room: float) -> None:
    world = _world()
    a, b = np.array([-1.0, 0.21, 1.0]), np.array([1.0, 0.21, 1.0])  # through cylinder 0
    assert not detour.sees(world, a, b, room)
    assert detour.sees(world, a + [0, 2.0, 0], b + [0, 2.0, 0], room)
    # from within the room, a line that only gets further away is one
    start = np.array([-0.217, 0.21 + 0.31 + 0.01, 1.0])
    assert detour.sees(world, start, start + [0, 1.0, 0], room)
    assert not detour.sees(world, start, start - [0, 0.05, 0], room)


def test_no_detour_where_there_is_no_room() -> None:
    world = _world()
    p0, goal = np.array([0.0, -1.0, 1.0]), np.array([0.0, 1.0, 1.0])
    # a corridor too narrow to pass the wall of the two cylinders
    assert detour.detour_point(p0, goal, (p0, goal), 0.2, world, 0.13) is None


def test_a_jammed_drone_aims_round_the_obstacles_that_hide_its_target_until_it_sees_it() -> None:
    config = PlannerConfig(world=_world())
    progress = Progress()
    start, goal = np.array([0.0, -0.3, 1.0]), np.array([0.0, 1.0, 1.0])  # in the notch
    progress.follow(start, np.zeros(3), goal, config)
    assert np.array_equal(progress.aim(start, config), goal)  # not jammed: its goal
    progress.idle = 3  # idle at rest with plans that pass (held by the station): step aside
    assert not progress.go_round(start, config)
    progress.stuck = 2  # its plans cut short for rounds, the wall hides the goal: a detour
    assert progress.go_round(start, config)
    assert progress.idle == progress.stuck == 0
    progress.follow(start, np.zeros(3), goal, config)
    point = progress.aim(start, config)
    assert not np.array_equal(point, goal) and progress.turned
    assert detour.sees(config.world, start, point, detour.need(config))
    assert detour.sees(config.world, point, goal, detour.need(config))
    # on its way there (not yet seeing the goal) it keeps the same point
    halfway = start + 0.3 * (point - start)
    progress.follow(halfway, np.zeros(3), goal, config)
    if not detour.sees(config.world, halfway, goal, detour.need(config)):
        assert np.array_equal(progress.aim(halfway, config), point) and not progress.turned
    # at the point it sees the goal: the goal again, and the round is linearised anew
    progress.follow(point, np.zeros(3), goal, config)
    assert np.array_equal(progress.aim(point, config), goal) and progress.turned


def test_without_obstacles_a_drone_aims_at_its_target() -> None:
    config = PlannerConfig()
    progress = Progress()
    start, goal = np.array([0.0, -1.0, 1.0]), np.array([0.0, 1.0, 1.0])
    progress.follow(start, np.zeros(3), goal, config)
    assert np.array_equal(progress.aim(start, config), goal) and not progress.turned
    assert not progress.go_round(start, config)
