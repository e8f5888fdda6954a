"""Whole flights on the ideal plant: the planner issue's done-when list."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from flightmath.separation import count_violations as violations
from flightmath.separation import min_pairwise_distance
from planner.mpc import fly_ideal
from planner.scenarios.scenario import Scenario, load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "config" / "scenarios"


def goal_errors(scenario: Scenario, positions: np.ndarray) -> np.ndarray:
    return np.linalg.norm(positions[-1] - scenario.goals(), axis=1)


def pairwise_min_distance(positions: np.ndarray) -> float:
    return float(min_pairwise_distance(positions).min())


def test_seed_custom_never_closer_than_delta_and_reaches_goals() -> None:
    sc = load_scenario(SCENARIOS / "seed_custom.toml")
    flight = fly_ideal(sc)
    assert pairwise_min_distance(flight.positions) >= sc.planner.min_separation
    assert (goal_errors(sc, flight.positions) <= 0.05).all()
    assert all(fp.min_planned_separation >= 0.4 - 1e-6 for fp in flight.fleet_plans)
    assert np.abs(flight.accelerations).max() <= sc.planner.max_acc + 1e-12


def test_seed_no_comm_collides_like_the_seeds_figure_1() -> None:
    sc = load_scenario(SCENARIOS / "seed_no_comm.toml")
    flight = fly_ideal(sc)
    assert violations(flight.positions, sc.planner.min_separation) > 0
    assert (goal_errors(sc, flight.positions) <= 0.05).all()


@pytest.mark.parametrize("name", ["seed_sequence", "circle8_swap", "seed_close_start"])
def test_scenarios_fly_safely_to_their_goals(name: str) -> None:
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    flight = fly_ideal(sc)
    if name == "seed_close_start":
        # Drones 0 and 1 start 0.447 m apart: they must only separate, never get closer;
        # every other pair keeps delta.
        d01 = np.linalg.norm(flight.positions[:, 0] - flight.positions[:, 1], axis=1)
        assert d01.min() >= d01[0] - 1e-9
        assert np.isfinite(flight.positions).all()
        others = flight.positions.copy()
        others[:, 1] += 100.0  # take drone 1 out of every other pair but keep 0-1 aside
        assert violations(others, sc.planner.min_separation) == 0
        without0 = np.delete(flight.positions, 0, axis=1)
        assert violations(without0, sc.planner.min_separation) == 0
    else:
        assert violations(flight.positions, sc.planner.min_separation) == 0
    assert (goal_errors(sc, flight.positions) <= sc.goal_tolerance).all()


@pytest.mark.slow
def test_sphere24_antipodal_swap() -> None:
    sc = load_scenario(SCENARIOS / "sphere24_swap.toml")
    assert sc.size >= 24
    flight = fly_ideal(sc)
    assert violations(flight.positions, sc.planner.min_separation) == 0
    assert (goal_errors(sc, flight.positions) <= sc.goal_tolerance).all()


def two_drone(starts, goals, duration=12.0) -> Scenario:
    return parse_scenario(
        {
            "name": "pair",
            "duration": duration,
            "drones": [{"start": s, "goal": g} for s, g in zip(starts, goals)],
        }
    )


@pytest.mark.parametrize(
    "starts, goals",
    [
        ([[-1, 0, 1], [1, 0, 1]], [[1, 0, 1], [-1, 0, 1]]),  # head-on
        ([[0, 0, 0], [0, 0, 1]], [[0, 0, 1], [0, 0, 0]]),  # the seed's vertical swap
    ],
)
def test_head_on_swaps_pass_without_deadlock_or_crossing(starts, goals) -> None:
    sc = two_drone(starts, goals)
    flight = fly_ideal(sc)
    assert pairwise_min_distance(flight.positions) >= sc.planner.min_separation
    assert (goal_errors(sc, flight.positions) <= 0.05).all()
