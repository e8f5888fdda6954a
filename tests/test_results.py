"""Results: separation metrics on known arrays, the summary.json contract, the CSV, the plots
(their axes and line data, and the PNG files as images)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from flightmath import separation
from flightmath.separation import (
    count_violations,
    min_pairwise_distance,
    nearest_neighbour_distance,
)
from gcs.results import summary as results
from gcs.results.plots import (
    acceleration_figure,
    plot_acceleration,
    plot_separation,
    plot_trajectories,
    separation_figure,
    trajectories_figure,
)
from gcs.results.summary import build_summary, default_run_dir, write_trajectories_csv
from planner.scenarios.scenario import Scenario, parse_scenario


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
    monkeypatch.setattr(separation, "CHUNK_BYTES", 1000)  # a few samples per chunk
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
        "uncertified",
        "messages_lost",
        "off_path",
        "rounds_stuck",
        "area_excess",
        "speed_excess",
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


def read_png(path: Path) -> np.ndarray:
    """The PNG as an (H, W, channels) array of floats in [0, 1]."""
    from matplotlib import image

    return image.imread(path)


def red_pixels(rgb: np.ndarray) -> int:
    """Pixels of red or its light shade (the diamonds, the delta line, the violation shading),
    not of an orange path: red well above green and blue, green and blue alike."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return int(np.count_nonzero((r - np.maximum(g, b) > 0.25) & (np.abs(g - b) < 0.1)))


def crossing_drones() -> tuple[np.ndarray, np.ndarray]:
    """Two drones that pass 0.1 m apart at t = 0.5 s: times (50,), positions (50, 2, 3)."""
    t = np.linspace(0.0, 1.0, 50)
    positions = np.zeros((50, 2, 3))
    positions[:, 0, 0] = t
    positions[:, 1, 0] = 1.0 - t
    positions[:, 1, 1] = 0.1
    return t, positions


def test_trajectories_figure_draws_each_path_and_the_close_points() -> None:
    t, positions = crossing_drones()
    fig = trajectories_figure(scenario(), positions, 0.4)
    (ax,) = fig.axes
    assert ax.name == "3d"
    paths = ax.get_lines()
    assert len(paths) == 2
    for m, line in enumerate(paths):
        x, y, z = line.get_data_3d()
        np.testing.assert_allclose(np.stack([x, y, z], axis=1), positions[:, m])
    close = nearest_neighbour_distance(positions)[:, 0] < 0.4
    assert 0 < close.sum() < len(t)
    # per drone: start, goal, final position, and its close points as red diamonds
    diamonds = [c for c in ax.collections if c.get_offsets().shape[0] == close.sum()]
    assert len(diamonds) == 2
    assert f"{int(close.sum())} of 50 samples < delta" in ax.get_title()
    assert [text.get_text() for text in ax.get_legend().get_texts()] == [
        "start",
        "goal",
        "final position",
        "closer than 0.4 m",
    ]


def test_separation_figure_plots_the_minimum_distance_and_delta() -> None:
    t, positions = crossing_drones()
    fig = separation_figure(t, positions, 0.4)
    (ax,) = fig.axes
    curve, delta_line = ax.get_lines()
    np.testing.assert_allclose(curve.get_xdata(), t)
    np.testing.assert_allclose(curve.get_ydata(), min_pairwise_distance(positions))
    assert list(delta_line.get_ydata()) == [0.4, 0.4]
    assert len(ax.collections) == 1  # the violation shading
    low = min_pairwise_distance(positions).min()
    assert ax.get_title() == f"minimum separation {low:.3f} m (required 0.4 m)"
    assert ax.get_ylim()[0] == 0.0


def test_acceleration_figure_has_a_row_per_drone_and_both_curves() -> None:
    t, commanded = crossing_drones()
    actual = commanded * 0.9
    fig = acceleration_figure(t, commanded, actual)
    assert len(fig.axes) == 2 * 3
    for r in range(2):
        for c in range(3):
            ax = fig.axes[3 * r + c]
            cmd, act = ax.get_lines()
            np.testing.assert_allclose(cmd.get_ydata(), commanded[:, r, c])
            np.testing.assert_allclose(act.get_ydata(), actual[:, r, c])
            assert ax.get_ylabel() == f"drone {r} a{'xyz'[c]} [m/s²]"
    one = acceleration_figure(t, commanded, actual[::2], drones=[1], t_actual=t[::2])
    assert len(one.axes) == 3
    cmd, act = one.axes[0].get_lines()
    np.testing.assert_allclose(act.get_xdata(), t[::2])
    np.testing.assert_allclose(act.get_ydata(), actual[::2, 1, 0])
    with pytest.raises(ValueError, match="no drone to plot"):
        acceleration_figure(t, commanded, actual, drones=[])


def test_plot_files_are_images_of_the_figures(tmp_path: Path) -> None:
    t, positions = crossing_drones()
    plot_trajectories(tmp_path / "trajectories.png", scenario(), positions, 0.4)
    plot_separation(tmp_path / "separation.png", t, positions, 0.4)
    plot_acceleration(tmp_path / "acc_all.png", t, positions, positions * 0.9)
    plot_acceleration(tmp_path / "acc_one.png", t, positions, positions, drones=[1])
    for name in ("trajectories", "separation", "acc_all", "acc_one"):
        image = read_png(tmp_path / f"{name}.png")
        height, width = image.shape[:2]
        assert width > 600 and height > 200, name  # the figure's size at its dpi, not a stub
        assert image[..., :3].std() > 0.05, name  # drawn on, not blank
    # the close approach is drawn in red: compared with the same drones 1 m apart, where only
    # the legend's diamond and the delta line are red
    far = positions.copy()
    far[:, 1, 1] = 1.0
    plot_trajectories(tmp_path / "far_trajectories.png", scenario(), far, 0.4)
    plot_separation(tmp_path / "far_separation.png", t, far, 0.4)
    for name, more in (("trajectories", 100), ("separation", 1000)):
        close = red_pixels(read_png(tmp_path / f"{name}.png")[..., :3])
        apart = red_pixels(read_png(tmp_path / f"far_{name}.png")[..., :3])
        assert close > apart + more, (name, close, apart)
    # one row of the grid is shorter than two
    assert read_png(tmp_path / "acc_one.png").shape[0] < read_png(tmp_path / "acc_all.png").shape[0]


def test_plot_single_drone(tmp_path: Path) -> None:
    positions = np.zeros((3, 1, 3))
    positions[:, 0, 2] = [0.0, 0.5, 1.0]
    fig = trajectories_figure(scenario(1), positions, 0.4)
    (line,) = fig.axes[0].get_lines()
    np.testing.assert_allclose(line.get_data_3d()[2], [0.0, 0.5, 1.0])
    assert "0 of 3 samples < delta" in fig.axes[0].get_title()
    sep = separation_figure(np.arange(3.0), positions, 0.4)
    assert np.all(np.isinf(sep.axes[0].get_lines()[0].get_ydata()))
    plot_trajectories(tmp_path / "one.png", scenario(1), positions, 0.4)
    plot_separation(tmp_path / "sep.png", np.arange(3.0), positions, 0.4)
    for name in ("one", "sep"):
        assert read_png(tmp_path / f"{name}.png")[..., :3].std() > 0.05, name


def test_results_and_separation_do_not_load_matplotlib() -> None:
    code = (
        "import sys, gcs.results.summary, flightmath.separation; "
        "print('matplotlib' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_default_run_dir() -> None:
    now = datetime(2026, 1, 2, 3, 4, 5)
    assert default_run_dir("seed-custom", now=now) == Path("runs/seed-custom-20260102-030405")
    assert default_run_dir("a b/c", root="/tmp/x", now=now) == Path("/tmp/x/a_b_c-20260102-030405")
    name = default_run_dir("seed-custom").name
    assert name.startswith("seed-custom-")
    datetime.strptime(name.removeprefix("seed-custom-"), "%Y%m%d-%H%M%S")


def test_nearest_neighbours_of_a_large_fleet_match_the_pairwise_minimum() -> None:
    # The same distances, so the same minima exactly (not merely close).
    rng = np.random.default_rng(3)
    positions = rng.uniform(-5, 5, size=(40, 120, 3))
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    distances = np.sqrt(np.einsum("kmnc,kmnc->kmn", diff, diff))
    distances[:, np.arange(120), np.arange(120)] = np.inf
    np.testing.assert_array_equal(nearest_neighbour_distance(positions), distances.min(axis=2))


def test_a_pair_exactly_at_delta_is_no_violation() -> None:
    """A pair resting at delta, or one float step below it (the planner's own sums land
    there), is within VIOLATION_TOLERANCE (1e-6 m); 2 um below is one violation per sample."""
    at = two_drones([0.4, 0.4, float(np.nextafter(0.4, 0.0)), 0.4 - 5e-7])
    assert count_violations(at, 0.4) == 0
    assert count_violations(two_drones([0.4, 0.4 - 2e-6, 0.4 - 2e-6]), 0.4) == 2
    summary = build_summary(scenario(), np.linspace(0, 1, 4), at, [], [], 0, 1)
    assert summary["violations"] == 0


def test_min_separation_between_samples_for_every_graph() -> None:
    """Two drones flying through each other between two 100 Hz samples (2 cm apart at each):
    the summary's minimum is the segments' 0.0, not the samples' 0.02."""
    positions = np.zeros((3, 2, 3))
    positions[:, 0, 0] = [-0.03, -0.01, 0.01]
    positions[:, 1, 0] = [0.03, 0.01, -0.01]
    assert min_pairwise_distance(positions).min() == pytest.approx(0.02)
    summary = build_summary(scenario(), np.array([0.0, 0.01, 0.02]), positions, [], [], 0, 1)
    assert summary["min_separation"] == pytest.approx(0.0, abs=1e-12)


def test_progress_per_drone() -> None:
    """Drone 0 flies its path straight; drone 1 leaves it by 0.5 m and stands still, short of
    its goal, for two of its four 0.25 s replan periods."""
    t = np.linspace(0.0, 1.0, 5)
    positions = np.zeros((5, 2, 3))
    positions[:, 0, 0] = t
    positions[:, 1] = [[0, 1, 0], [0.2, 1.5, 0], [0.2, 1.5, 0], [0.2, 1.5, 0], [1.0, 1, 0]]
    sc = parse_scenario({
        "name": "p", "duration": 1.0, "planner": {"replan_period": 0.25, "horizon": 10},
        "world": {"floor": -0.1, "max_speed_horizontal": 3.0},
        "drones": [{"start": [0.0, float(i), 0.0], "goal": [1.0, float(i), 0.0]}
                   for i in range(2)],
    })
    summary = build_summary(sc, t, positions, [], [], 0, 4)
    assert summary["off_path"] == pytest.approx([0.0, 0.5])
    assert summary["rounds_stuck"] == [0, 2]
    assert summary["area_excess"] == pytest.approx(-0.1)
    assert summary["speed_excess"] == pytest.approx(np.hypot(3.2, 2.0) - 3.0)
