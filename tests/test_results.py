"""Results: separation metrics on known arrays, the summary.json contract, the CSV, the plots."""

from __future__ import annotations

import csv
import json
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs import results
from gcs.results import (
    build_summary,
    count_violations,
    default_run_dir,
    min_pairwise_distance,
    nearest_neighbour_distance,
    plot_acceleration,
    plot_separation,
    plot_trajectories,
    write_trajectories_csv,
)
from planner.scenario import Scenario, parse_scenario

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def two_drones(gaps: list[float]) -> np.ndarray:
    """Drone 0 at the origin, drone 1 at (0, gap, 0): shape (K, 2, 3)."""
    positions = np.zeros((len(gaps), 2, 3))
    positions[:, 1, 1] = gaps
    return positions


def scenario(size: int = 2, delta: float = 0.4, tolerance: float = 0.05) -> Scenario:
    return parse_scenario(
        {
            "name": "known",
            "duration": 1.0,
            "goal_tolerance": tolerance,
            "planner": {"min_separation": delta},
            "drones": [
                {"start": [0.0, float(i), 0.0], "goal": [1.0, float(i), 0.0]} for i in range(size)
            ],
        }
    )


def test_min_pairwise_distance_two_drones() -> None:
    gaps = [1.0, 0.5, 0.3, 0.39, 0.4, 2.0]
    np.testing.assert_allclose(min_pairwise_distance(two_drones(gaps)), gaps)


def test_count_violations_two_drones() -> None:
    positions = two_drones([1.0, 0.5, 0.3, 0.39, 0.4, 2.0])
    assert count_violations(positions, 0.4) == 2  # 0.4 itself is not closer than 0.4
    assert count_violations(positions, 0.3) == 0
    assert count_violations(positions, 10.0) == 6


def test_three_drones_known_geometry() -> None:
    # A 3-4-5 right triangle: pair distances 3, 4, 5.
    positions = np.array([[[0, 0, 0], [3, 0, 0], [0, 4, 0]]], dtype=float)
    assert min_pairwise_distance(positions).tolist() == [3.0]
    assert count_violations(positions, 4.5) == 2
    np.testing.assert_allclose(nearest_neighbour_distance(positions), [[3, 3, 4]])


def test_single_drone() -> None:
    positions = np.zeros((4, 1, 3))
    assert np.all(np.isinf(min_pairwise_distance(positions)))
    assert count_violations(positions, 1.0) == 0


def test_bad_shape() -> None:
    with pytest.raises(ValueError, match=r"shape \(K, M, 3\)"):
        min_pairwise_distance(np.zeros((4, 3)))


def test_chunking_matches_direct(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(7)
    positions = rng.normal(size=(257, 6, 3))
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    distances = np.linalg.norm(diff, axis=3) + np.where(np.eye(6, dtype=bool), np.inf, 0.0)
    direct_min = distances.min(axis=(1, 2))
    direct_count = int((np.triu(distances < 0.8, k=1)).sum())
    monkeypatch.setattr(results, "CHUNK_BYTES", 1000)  # a few samples per chunk
    np.testing.assert_allclose(min_pairwise_distance(positions), direct_min)
    assert count_violations(positions, 0.8) == direct_count
    np.testing.assert_allclose(nearest_neighbour_distance(positions), distances.min(axis=2))


def test_summary_keys_and_values() -> None:
    t = np.linspace(0.0, 1.0, 5)
    positions = two_drones([1.0, 0.5, 0.3, 0.39, 0.4])
    positions[:, :, 0] = 1.0  # both end on x = 1
    positions[-1, 1, 0] = 1.1  # drone 1 ends 0.1 m from its goal (1, 1, 0) in x ...
    positions[-1, 1, 1] = 1.0  # ... on its goal's y
    summary = build_summary(
        scenario(),
        t,
        positions,
        plan_times_s=[0.01, 0.02, 0.03],
        iterations=[10, 20, 45],
        fallbacks=1,
        replans=3,
        extra={"tracking_error": {"max": 0.2}},
    )
    assert list(summary) == [
        "scenario",
        "drones",
        "duration",
        "min_separation",
        "min_separation_required",
        "violations",
        "goal_error",
        "reached",
        "replans",
        "plan_time_s",
        "admm_iterations",
        "fallbacks",
        "tracking_error",
    ]
    assert summary["scenario"] == "known"
    assert summary["drones"] == 2
    assert summary["duration"] == 1.0
    assert summary["min_separation"] == pytest.approx(0.3)
    assert summary["min_separation_required"] == 0.4
    assert summary["violations"] == 2
    assert summary["goal_error"] == pytest.approx([0.0, 0.1])
    assert summary["reached"] == [True, False]
    assert summary["replans"] == 3
    assert summary["plan_time_s"] == pytest.approx({"p50": 0.02, "p99": 0.0298, "max": 0.03})
    assert summary["admm_iterations"] == pytest.approx({"mean": 25.0, "max": 45.0})
    assert summary["fallbacks"] == 1
    assert summary["tracking_error"] == {"max": 0.2}
    json.dumps(summary, allow_nan=False)  # plain JSON


def test_summary_goal_tolerance_from_scenario() -> None:
    positions = np.zeros((2, 1, 3))
    positions[-1, 0] = [1.0, 0.0, 0.09]
    kwargs: dict[str, Any] = {"plan_times_s": [], "iterations": [], "fallbacks": 0, "replans": 0}
    loose = build_summary(scenario(1, tolerance=0.1), [0, 1], positions, **kwargs)
    tight = build_summary(scenario(1, tolerance=0.05), [0, 1], positions, **kwargs)
    assert loose["reached"] == [True] and tight["reached"] == [False]
    assert loose["min_separation"] is None  # one drone: no pair
    assert loose["plan_time_s"] == {"p50": None, "p99": None, "max": None}
    json.dumps(loose, allow_nan=False)


def test_summary_extra_cannot_replace_contract_keys() -> None:
    with pytest.raises(ValueError, match="violations"):
        build_summary(
            scenario(), [0, 1], two_drones([1, 1]), [0.1], [1], 0, 1, extra={"violations": 0}
        )


def test_summary_dataclass_to_json() -> None:
    summary = results.make_summary(scenario(), [0, 1], two_drones([1, 1]), [0.1], [3], 0, 1)
    data = json.loads(summary.to_json())
    assert data["admm_iterations"] == {"mean": 3.0, "max": 3.0}
    assert "extra" not in data


def test_write_summary_json(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    results.write_summary_json(path, {"a": np.float64(1.5), "b": np.arange(2)})
    assert json.loads(path.read_text()) == {"a": 1.5, "b": [0, 1]}


def test_trajectories_csv(tmp_path: Path) -> None:
    k, m = 4, 3
    t = np.arange(k) * 0.1
    p = np.arange(k * m * 3, dtype=float).reshape(k, m, 3)
    path = tmp_path / "trajectories.csv"
    write_trajectories_csv(path, t, p, p + 1000, p + 2000)
    with path.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az"]
    assert len(rows) == 1 + k * m
    # Row of sample 2, drone 1.
    row = [float(x) for x in rows[1 + 2 * m + 1]]
    assert row[0] == pytest.approx(0.2)
    assert row[1] == 1 and rows[1 + 2 * m + 1][1] == "1"
    assert row[2:5] == p[2, 1].tolist()
    assert row[5:8] == (p[2, 1] + 1000).tolist()
    assert row[8:11] == (p[2, 1] + 2000).tolist()


def test_trajectories_csv_shape_mismatch(tmp_path: Path) -> None:
    p = np.zeros((4, 2, 3))
    with pytest.raises(ValueError, match="shapes differ"):
        write_trajectories_csv(tmp_path / "x.csv", np.zeros(3), p, p, p)


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC)
    assert len(data) > 5000


def test_plots(tmp_path: Path) -> None:
    t = np.linspace(0.0, 1.0, 50)
    positions = np.zeros((50, 2, 3))
    positions[:, 0, 0] = t
    positions[:, 1, 0] = 1.0 - t
    positions[:, 1, 1] = 0.1  # they pass 0.1 m apart: red diamonds and a shaded dip
    plot_trajectories(tmp_path / "trajectories.png", scenario(), positions, 0.4)
    plot_separation(tmp_path / "separation.png", t, positions, 0.4)
    plot_acceleration(tmp_path / "acc_all.png", t, positions, positions * 0.9)
    plot_acceleration(
        tmp_path / "acc_one.png",
        t,
        positions,
        positions[::2],
        drones=[1],
        t_actual=t[::2],
    )
    for name in ("trajectories", "separation", "acc_all", "acc_one"):
        assert_png(tmp_path / f"{name}.png")


def test_plot_single_drone(tmp_path: Path) -> None:
    positions = np.zeros((3, 1, 3))
    positions[:, 0, 2] = [0.0, 0.5, 1.0]
    plot_trajectories(tmp_path / "one.png", scenario(1), positions, 0.4)
    plot_separation(tmp_path / "sep.png", np.arange(3.0), positions, 0.4)
    assert_png(tmp_path / "one.png")
    assert_png(tmp_path / "sep.png")


def test_default_run_dir() -> None:
    now = datetime(2026, 1, 2, 3, 4, 5)
    assert default_run_dir("seed-custom", now=now) == Path("runs/seed-custom-20260102-030405")
    assert default_run_dir("a b/c", root="/tmp/x", now=now) == Path("/tmp/x/a_b_c-20260102-030405")
    name = default_run_dir("seed-custom").name
    assert name.startswith("seed-custom-")
    datetime.strptime(name.removeprefix("seed-custom-"), "%Y%m%d-%H%M%S")
