"""The shipped scenario files: each loads, and the seed's are the seed's."""

from __future__ import annotations

import logging
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scenario_factory import (
    PAIR_GRAPHS,
    ROOT,
    SCENARIOS,
    SEED_GOALS,
    SEED_STARTS,
)

from planner.config import PlannerConfig
from planner.scenarios.scenario import (
    load_scenario,
)
from planner.world import World


def test_scenarios_are_shipped() -> None:
    names = {p.stem for p in SCENARIOS}
    assert {
        "seed_custom",
        "seed_no_comm",
        "seed_sequence",
        "circle8_swap",
        "sphere24_swap",
        "seed_close_start",
    } <= names


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenario_loads(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.source == str(path)
    assert scenario.size >= 1
    assert scenario.starts().shape == (scenario.size, 3)
    assert scenario.goals().shape == (scenario.size, 3)
    assert scenario.duration > 0
    if path.stem != "seed_close_start":
        assert scenario.warnings == ()


def test_seed_custom_is_the_seed() -> None:
    scenario = load_scenario(ROOT / "config/scenarios/seed_custom.toml")
    np.testing.assert_array_equal(scenario.starts(), SEED_STARTS)
    np.testing.assert_array_equal(scenario.goals(), SEED_GOALS)
    assert scenario.duration == 10.0
    assert scenario.graph.kind == "complete"
    # every value spelled out is the seed's; its world is the default floor only
    assert scenario.planner == PlannerConfig(world=World(floor=-1.5))
    # ... and spelled out it is: the [planner] table holds every seed value.
    data = tomllib.loads((ROOT / "config/scenarios/seed_custom.toml").read_text())
    seed_keys = {"horizon", "dt", "replan_period", "min_separation", "max_acc", "rho"}
    seed_keys |= {"max_iterations", "q_position", "q_velocity", "r_acceleration"}
    assert set(data["planner"]) == seed_keys


def test_seed_no_comm_differs_only_in_graph() -> None:
    custom = load_scenario(ROOT / "config/scenarios/seed_custom.toml")
    no_comm = load_scenario(ROOT / "config/scenarios/seed_no_comm.toml")
    assert no_comm.graph.kind == "none"
    assert no_comm.planner == custom.planner
    np.testing.assert_array_equal(no_comm.starts(), custom.starts())
    np.testing.assert_array_equal(no_comm.goals(), custom.goals())


def test_seed_sequence_graphs() -> None:
    scenario = load_scenario(ROOT / "config/scenarios/seed_sequence.toml")
    assert scenario.graph.kind == "sequence"
    assert scenario.graph.update_every == 1
    assert len(scenario.graph.sequence) == 2
    for got, want in zip(scenario.graph.sequence, PAIR_GRAPHS):
        assert got.dtype == np.bool_
        np.testing.assert_array_equal(got, np.array(want, dtype=bool))
    starts = scenario.starts()
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.linalg.norm(starts[i] - starts[j]) >= 0.6


@pytest.mark.parametrize(
    ("stem", "size", "min_gap"),
    [("circle8_swap", 8, 0.6), ("sphere24_swap", 24, 0.8)],
)
def test_antipodal_swaps(stem: str, size: int, min_gap: float) -> None:
    scenario = load_scenario(ROOT / f"config/scenarios/{stem}.toml")
    assert scenario.size == size
    starts, goals = scenario.starts(), scenario.goals()
    midpoints = (starts + goals) / 2  # every drone flies through the same centre
    np.testing.assert_allclose(midpoints, np.broadcast_to(midpoints[0], midpoints.shape), atol=2e-3)
    gaps = np.linalg.norm(starts[:, None] - starts[None], axis=2) + 1e9 * np.eye(size)
    assert gaps.min() >= min_gap


def test_close_start_warns(caplog: pytest.LogCaptureFixture) -> None:
    path = ROOT / "config/scenarios/seed_close_start.toml"
    with caplog.at_level(logging.WARNING, logger="planner.scenarios.scenario"):
        scenario = load_scenario(path)
    assert scenario.size == 4
    assert scenario.planner.min_separation == 0.5
    assert scenario.warnings == (
        f"{path}: drones 0 and 1 start 0.447 m apart, closer than planner.min_separation = 0.5 m",
    )
    assert scenario.warnings[0] in caplog.text


# --- values -------------------------------------------------------------------------------------
