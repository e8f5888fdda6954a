"""Smoke tests of the benchmarks' builders at a tiny size (the benchmarks themselves print
JSON and are run by hand; unit tests never assert on wall time)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_centralised  # noqa: E402
import bench_scale  # noqa: E402


def test_centralised_comparison_of_a_tiny_fleet() -> None:
    result = bench_centralised.bench("random", 3, seed=1, rounds=2)
    assert result["rounds"] == 2 and result["rounds_compared"] == 2
    # Few coupled pairs converge: the ADMM's plans cost what the optimum costs.
    assert result["ratio"] == pytest.approx(1.0, abs=1e-3)
    assert result["cost_flown"] >= result["cost_admm"]


def test_scale_case_and_figure(tmp_path: Path) -> None:
    result = bench_scale.run_case("grid-swap", 2, rounds=2)
    assert result["rounds"] == 2 and result["truncated"] and result["violations"] == 0
    assert set(result["replan_ms"]) == {"p50", "p99", "max"}
    path = tmp_path / "scale.png"
    bench_scale.scale_figure([result, {**result, "drones": 4}]).savefig(path)
    assert path.stat().st_size > 0
