"""Generated scenarios (planner/scenarios/generator.py): deterministic, spaced, and readable by the
scenario reader once written (planner/scenarios/writer.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from planner.exceptions import GeneratorError
from planner.scenarios.generator import (
    KINDS,
    MIN_SPACING,
    PLANNER_SETTINGS,
    generate,
    scenario_document,
)
from planner.scenarios.scenario import load_scenario, parse_scenario
from planner.scenarios.writer import scenario_toml

ROOT = Path(__file__).resolve().parents[1]


@settings(max_examples=40, deadline=None)
@given(
    kind=st.sampled_from(KINDS),
    drones=st.integers(1, 120),
    seed=st.integers(0, 2**31 - 1),
    delta=st.sampled_from([0.2, 0.3, 0.4, 0.5, 0.75]),
)
def test_written_scenarios_load_back_spaced(
    tmp_path_factory: pytest.TempPathFactory, kind: str, drones: int, seed: int, delta: float
) -> None:
    layout = generate(kind, drones, seed, delta)
    path = tmp_path_factory.mktemp("gen") / "s.toml"
    path.write_text(scenario_toml(scenario_document(layout), comment="generated"), "utf-8")
    scenario = load_scenario(path)
    assert scenario.size == drones and not scenario.warnings
    np.testing.assert_array_equal(scenario.starts(), layout.starts)
    np.testing.assert_array_equal(scenario.goals(), layout.goals)
    assert scenario.duration == layout.duration
    assert scenario.planner.min_separation == delta
    for name, value in PLANNER_SETTINGS.items():
        assert getattr(scenario.planner, name) == value
    assert scenario.graph.kind == "complete"
    if drones > 1:
        for points in (layout.starts, layout.goals):
            assert pdist(points).min() >= MIN_SPACING * delta - 1e-9
    assert layout.starts[:, 2].min() > 0 and layout.goals[:, 2].min() > 0


@pytest.mark.parametrize("kind", KINDS)
def test_layouts_are_deterministic(kind: str) -> None:
    a, b = generate(kind, 30, seed=7), generate(kind, 30, seed=7)
    np.testing.assert_array_equal(a.starts, b.starts)
    np.testing.assert_array_equal(a.goals, b.goals)


def test_random_layouts_differ_by_seed() -> None:
    assert not np.array_equal(generate("random", 10, 1).starts, generate("random", 10, 2).starts)


@pytest.mark.parametrize("kind", ["sphere-swap", "circle-swap", "grid-swap"])
def test_swaps_mirror_through_the_centre(kind: str) -> None:
    layout = generate(kind, 27)
    centre = (layout.starts + layout.goals) / 2
    np.testing.assert_allclose(centre, np.broadcast_to(centre[0], centre.shape), atol=1.5e-3)


def test_the_24_drone_sphere_is_the_shipped_one() -> None:
    shipped = load_scenario(ROOT / "config" / "scenarios" / "sphere24_swap.toml")
    layout = generate("sphere-swap", 24)
    np.testing.assert_array_equal(layout.starts, shipped.starts())
    np.testing.assert_array_equal(layout.goals, shipped.goals())
    generated = parse_scenario(scenario_document(layout))
    assert generated.planner == shipped.planner


@pytest.mark.parametrize(
    ("kwargs", "parameter"),
    [
        ({"kind": "blob", "drones": 3}, "kind"),
        ({"kind": "random", "drones": 0}, "drones"),
        ({"kind": "random", "drones": 3, "min_separation": 0.0}, "min_separation"),
        ({"kind": "random", "drones": 3, "min_separation": float("nan")}, "min_separation"),
        ({"kind": "random", "drones": 3, "seed": -1}, "seed"),
    ],
)
def test_bad_requests_name_the_parameter(kwargs: dict, parameter: str) -> None:
    with pytest.raises(GeneratorError) as info:
        generate(**kwargs)
    assert info.value.parameter == parameter
    assert str(info.value).startswith(f"{parameter} = ")


def test_the_writer_refuses_what_toml_cannot_hold() -> None:
    with pytest.raises(TypeError, match="finite"):
        scenario_toml({"name": "x", "duration": float("inf")})
