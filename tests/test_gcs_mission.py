"""Missions: goals, waypoints, and goals changed while flying."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.mission import Mission


def test_goals_only() -> None:
    m = Mission.from_goals([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    assert np.allclose(m.targets(), [[1, 0, 0], [0, 1, 0]])
    assert m.update(5.0, np.zeros((2, 3)), np.zeros((2, 3))) == []
    assert np.allclose(m.goals(), m.targets())


def test_waypoint_reached_only_when_near_and_slow() -> None:
    m = Mission([[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]], tolerance=0.1, slow_speed=0.2)
    m.start(0.0)
    near = np.array([[1.05, 0.0, 0.0]])
    assert m.update(1.0, near, np.array([[1.0, 0.0, 0.0]])) == []  # near but fast
    assert m.update(1.1, np.array([[0.5, 0.0, 0.0]]), np.zeros((1, 3))) == []  # slow, far
    assert m.update(1.2, near, np.array([[0.1, 0.0, 0.0]])) == [0]
    assert np.allclose(m.target(0), [2, 0, 0])
    assert m.remaining(0) == 0
    assert m.events[-1].reason == "reached"
    # the goal is never left
    assert m.update(9.0, np.array([[2.0, 0.0, 0.0]]), np.zeros((1, 3))) == []


def test_waypoint_period_advances_without_reaching() -> None:
    m = Mission([[[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [3.0, 0.0, 0.0]]], waypoint_period=2.0)
    m.start(10.0)
    far = np.zeros((1, 3))
    assert m.update(11.9, far, far) == []
    assert m.update(12.0, far, far) == [0]
    assert m.events[-1].reason == "period"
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
    assert m.events[-1].reason == "goal changed"
    with pytest.raises(IndexError, match="drone 7 is not in this mission of 2 drones"):
        m.set_goal(7, [0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="must be finite"):
        m.set_goal(1, [0.0, float("nan"), 0.0])


def test_lost_drones_with_nan_positions_are_skipped() -> None:
    m = Mission([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]], waypoint_period=1.0)
    nan = np.full((1, 3), np.nan)
    assert m.update(5.0, nan, nan) == []
