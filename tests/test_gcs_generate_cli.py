"""`swarm-gcs scenario KIND --drones M ... --out FILE.toml`: writes a scenario the planner
reads; bad arguments exit 2 naming the option."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs.cli.main import main
from planner.scenarios.generator import KINDS, MAX_NEIGHBOURS
from planner.scenarios.scenario import load_scenario


@pytest.mark.parametrize("kind", KINDS)
def test_writes_a_scenario_that_loads(tmp_path: Path, kind: str) -> None:
    out = tmp_path / "sub" / f"{kind}.toml"
    assert main(["scenario", kind, "--drones", "6", "--seed", "3", "--out", str(out)]) == 0
    scenario = load_scenario(out)
    assert scenario.size == 6 and scenario.planner.min_separation == 0.4
    assert out.read_text().startswith("# ")
    assert "--seed 3" in out.read_text().splitlines()[1]


def test_min_separation_reaches_the_planner(tmp_path: Path) -> None:
    out = tmp_path / "s.toml"
    assert main(["scenario", "grid-swap", "--drones", "8", "--min-separation", "0.6",
                 "--out", str(out)]) == 0
    assert load_scenario(out).planner.min_separation == 0.6


def test_large_fleets_get_the_neighbour_cap_unless_told(tmp_path: Path) -> None:
    out = tmp_path / "s.toml"
    assert main(["scenario", "sphere-swap", "--drones", "26", "--out", str(out)]) == 0
    assert load_scenario(out).graph.max_neighbours == MAX_NEIGHBOURS
    assert f"--max-neighbours {MAX_NEIGHBOURS}" in out.read_text().splitlines()[1]
    assert main(["scenario", "sphere-swap", "--drones", "25", "--out", str(out)]) == 0
    assert load_scenario(out).graph.max_neighbours == 0  # the cap would cut nothing
    assert main(["scenario", "sphere-swap", "--drones", "26", "--max-neighbours", "0",
                 "--out", str(out)]) == 0
    assert load_scenario(out).graph.max_neighbours == 0
    assert main(["scenario", "random", "--drones", "6", "--max-neighbours", "3",
                 "--out", str(out)]) == 0
    assert load_scenario(out).graph.max_neighbours == 3


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["--drones", "0"], "--drones 0"),
        (["--drones", "4", "--max-neighbours", "-1"], "--max-neighbours -1"),
        (["--drones", "4", "--min-separation", "-0.5"], "--min-separation -0.5"),
        (["--drones", "4", "--seed", "-2"], "--seed -2"),
    ],
)
def test_bad_values_exit_2_naming_the_option(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], option: str
) -> None:
    out = tmp_path / "s.toml"
    assert main(["scenario", "random", *argv, "--out", str(out)]) == 2
    assert f"swarm-gcs scenario: error: {option}: expected" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (["blob", "--drones", "3"], "argument kind"),
        (["random", "--drones", "many"], "argument --drones"),
        (["random"], "--drones"),
    ],
)
def test_malformed_arguments_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], named: str
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["scenario", *argv, "--out", str(tmp_path / "s.toml")])
    assert info.value.code == 2
    assert named in capsys.readouterr().err


def test_an_unwritable_out_exits_1(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["scenario", "random", "--drones", "2", "--out", str(blocker / "s.toml")]) == 1
    assert "--out" in capsys.readouterr().err
