"""The shipped flight-area scenarios: the seed's 5 drones round a pole and a box (in `plan` and
in `sim`, the simulator's truth checked) and a fenced 24-drone sphere swap, judged with the
geometry of tests/flight_area_cases.py (not the planner's)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from flight_area_cases import fence_excess, fence_polygon, obstacle_distance

from gcs.simflight.flight import fly_scenario
from planner.mpc import fly_ideal
from planner.scenarios.reader import read_toml
from planner.scenarios.scenario import Scenario, load_scenario

SCENARIOS = Path(__file__).resolve().parents[1] / "config" / "scenarios"


def world_table(name: str) -> dict[str, Any]:
    return dict(read_toml(SCENARIOS / f"{name}.toml")["world"])


def worst_excess(world: dict[str, Any], positions: np.ndarray) -> dict[str, float]:
    """[m] How far (K, M, 3) positions went beyond each limit of the [world] table (<= 0)."""
    z = positions[..., 2]
    out = {"floor": float((world["floor"] - z).max())}
    if "ceiling" in world:
        out["ceiling"] = float((z - world["ceiling"]).max())
    poly = fence_polygon(world.get("fence"))
    if poly is not None:
        out["fence"] = float(fence_excess(poly, positions[..., :2]).max())
    for k, ob in enumerate(world.get("obstacles", [])):
        out[f"obstacle{k}"] = float((ob["margin"] - obstacle_distance(ob, positions)).max())
    return out


def test_seed_obstacles_in_plan_flies_round_them() -> None:
    scenario = load_scenario(SCENARIOS / "seed_obstacles.toml")
    world = world_table("seed_obstacles")
    flight = fly_ideal(scenario)
    excess = worst_excess(world, flight.positions)
    assert max(excess.values()) <= 1e-6, excess
    assert np.linalg.norm(flight.positions[-1] - scenario.goals(), axis=1).max() <= 0.05
    # the obstacles are in the way: the seed's own flight (no world) goes through both margins
    seed = fly_ideal(load_scenario(SCENARIOS / "seed_custom.toml"))
    through = worst_excess(world, seed.positions)
    assert through["obstacle0"] > 0.05 and through["obstacle1"] > 0.05, through


def test_sphere24_fenced_stays_inside_its_fence() -> None:
    scenario = load_scenario(SCENARIOS / "sphere24_fenced.toml")
    world = world_table("sphere24_fenced")
    flight = fly_ideal(scenario)
    excess = worst_excess(world, flight.positions)
    assert max(excess.values()) <= 1e-6, excess
    assert np.linalg.norm(flight.positions[-1] - scenario.goals(), axis=1).max() <= 0.05
    speed = np.linalg.norm(flight.velocities[..., :2], axis=-1).max()
    assert speed <= world["max_speed_horizontal"] + 1e-9


@pytest.mark.timeout(150)
async def test_seed_obstacles_in_sim_on_the_truth(tmp_path: Path) -> None:
    """Real time, the simulated vehicles: their true trajectories keep the area and the
    obstacles' margins (the station plans with them shrunk by its 0.1 m tracking margin)."""
    scenario: Scenario = load_scenario(SCENARIOS / "seed_obstacles.toml")
    summary = await fly_scenario(scenario, tmp_path)
    track = np.genfromtxt(tmp_path / "trajectories.csv", delimiter=",", names=True)
    m = scenario.size
    positions = np.stack([np.column_stack([track[track["drone"] == i][c] for c in "xyz"])
                          for i in range(m)], axis=1)
    excess = worst_excess(world_table("seed_obstacles"), positions)
    assert max(excess.values()) <= 0.0, excess
    assert summary["area_excess"] <= 0.0
    assert summary["violations"] == 0 and summary["min_separation"] >= 0.4
    assert max(summary["goal_error"]) <= 0.1
    assert summary["deadline_misses"] == 0
