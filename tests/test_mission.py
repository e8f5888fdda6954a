"""The one mission (`planner.scenarios.mission`): goals, waypoints, and goals changed in flight."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from planner.scenarios.mission import WAYPOINT_SPEED, Mission
from planner.scenarios.scenario import parse_scenario


def test_goals_only() -> None:
    m = Mission([[[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]]])
    assert np.allclose(m.targets(), [[1, 0, 0], [0, 1, 0]])
    assert m.update(5.0, np.zeros((2, 3)), np.zeros((2, 3))) == []
    assert np.allclose(m.goals(), m.targets())


def test_waypoint_reached_only_when_near_and_slow(caplog: pytest.LogCaptureFixture) -> None:
    m = Mission([[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]], tolerance=0.1, slow_speed=0.2)
    m.start(0.0)
    near = np.array([[1.05, 0.0, 0.0]])
    assert m.update(1.0, near, np.array([[1.0, 0.0, 0.0]])) == []  # near but fast
    assert m.update(1.1, np.array([[0.5, 0.0, 0.0]]), np.zeros((1, 3))) == []  # slow, far
    with caplog.at_level(logging.INFO, logger="planner.scenarios.mission"):
        assert m.update(1.2, near, np.array([[0.1, 0.0, 0.0]])) == [0]
    assert np.allclose(m.target(0), [2, 0, 0])
    assert m.remaining(0) == 0
    assert "drone 0: next target [2.0, 0.0, 0.0] (reached)" in caplog.messages
    # the goal is never left
    assert m.update(9.0, np.array([[2.0, 0.0, 0.0]]), np.zeros((1, 3))) == []


def test_waypoint_period_advances_without_reaching(caplog: pytest.LogCaptureFixture) -> None:
    m = Mission([[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]]], waypoint_period=2.0)
    m.start(10.0)
    far = np.zeros((1, 3))
    assert m.update(11.9, far, far) == []
    with caplog.at_level(logging.INFO, logger="planner.scenarios.mission"):
        assert m.update(12.0, far, far) == [0]
    assert caplog.messages == ["drone 0: next target [2.0, 0.0, 0.0] (period)"]
    assert m.update(13.0, far, far) == []  # the clock restarts at each waypoint
    assert m.update(14.0, far, far) == [0]
    assert np.allclose(m.target(0), [3, 0, 0])
    assert m.update(100.0, far, far) == []


def test_set_goal_drops_the_remaining_route() -> None:
    m = Mission([[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]]])
    m.set_goal(0, [5.0, 5.0, 5.0], t=3.0)
    assert np.allclose(m.target(0), [5, 5, 5])
    assert m.remaining(0) == 0
    assert np.allclose(m.target(1), [0, 0, 1])
    assert np.allclose(m.goals(), [[5, 5, 5], [0, 0, 1]])
    assert np.allclose(m.goal(0), [5, 5, 5])
    with pytest.raises(IndexError, match="drone 7 is not in this mission of 2 drones"):
        m.set_goal(7, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="must be finite"):
        m.set_goal(1, [0.0, float("nan"), 0.0])


def test_lost_drones_with_nan_positions_are_skipped() -> None:
    m = Mission([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]], waypoint_period=1.0)
    nan = np.full((1, 3), np.nan)
    assert m.update(5.0, nan, nan) == []


def test_one_waypoint_speed_for_plan_and_sim() -> None:
    """0.2 m/s for everyone: a drone at its waypoint at 0.15 m/s has reached it (the ideal
    plant's mission used to require 0.1 m/s), one at 0.25 m/s has not."""
    assert WAYPOINT_SPEED == 0.2
    route = [[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]]
    at = np.array([[1.0, 0.0, 0.0]])
    assert Mission(route).update(1.0, at, np.array([[0.0, 0.25, 0.0]])) == []
    assert Mission(route).update(1.0, at, np.array([[0.0, 0.15, 0.0]])) == [0]


def test_from_scenario() -> None:
    scenario = parse_scenario(
        {
            "name": "t",
            "duration": 5.0,
            "goal_tolerance": 0.1,
            "waypoint_period": 3.0,
            "drones": [
                {"start": [0, 0, 0], "waypoints": [[1, 0, 0], [1, 1, 0]], "goal": [2, 2, 0]},
                {"start": [5, 0, 0], "waypoints": [[5, 1, 0], [5, 2, 0]]},  # last one is the goal
            ],
        }
    )
    m = Mission.from_scenario(scenario)
    assert (m.tolerance, m.waypoint_period, m.slow_speed) == (0.1, 3.0, WAYPOINT_SPEED)
    assert np.allclose(m.targets(), [[1, 0, 0], [5, 1, 0]])
    assert np.allclose(m.goals(), [[2, 2, 0], [5, 2, 0]])
    assert (m.remaining(0), m.remaining(1)) == (2, 1)
    assert m.update(3.0, scenario.starts(), np.zeros((2, 3))) == [0, 1]
    assert np.allclose(m.targets(), [[1, 1, 0], [5, 2, 0]])
