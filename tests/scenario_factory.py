"""Scenario data shared by the scenario tests: minimal documents, errors, files."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from planner.exceptions import ScenarioError
from planner.scenarios.scenario import (
    parse_scenario,
)

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = sorted((ROOT / "config" / "scenarios").glob("*.toml"))
SEED_STARTS = [(0, 0.5, 0), (0.2, 0.9, 0), (1, 0.3, 0), (0, 0, 0), (0, 0, 1)]
SEED_GOALS = [(1, 1.4, 0), (0.6, 0.4, 0), (0, 0.9, 0), (0, 0, 1), (0, 0, 0)]

PAIR_GRAPHS = [
    [[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]],
    [[0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0]],
]


def minimal(size: int = 2) -> dict[str, Any]:
    """A valid scenario of `size` drones 1 m apart along x."""
    return {
        "name": "test",
        "duration": 5.0,
        "drones": [
            {"start": [float(i), 0.0, 0.0], "goal": [float(i), 2.0, 0.0]} for i in range(size)
        ],
    }


def error_of(data: dict[str, Any], source: str = "scn.toml", **kwargs: Any) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, source=source, **kwargs)
    return info.value


def write(tmp_path: Path, text: str, name: str = "bad.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# --- shipped scenarios --------------------------------------------------------------------------

VECTOR = "a list of 3 finite numbers [x, y, z] in [m]"
