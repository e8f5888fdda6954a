"""The [failsafe] table of scenario and fleet files (planner/scenarios/failsafe_table.py), read
by the one reader: presets, fields replaced, the defaults ("none" in both kinds of file), and
errors that name the file, the dotted key, the value and what was expected (exit 2 in the CLI)."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest
from scenario_factory import error_of, minimal

from gcs.cli.main import main
from planner.config import PX4_HOLD_DEFAULTS, SIMULATOR_HOLD
from planner.scenarios.scenario import parse_scenario


def with_failsafe(table: dict[str, Any]) -> dict[str, Any]:
    return {**minimal(), "failsafe": table}


def test_presets_fields_and_the_default() -> None:
    assert parse_scenario(minimal()).failsafe is None
    assert parse_scenario(with_failsafe({"kind": "simulator"})).failsafe == SIMULATOR_HOLD
    assert parse_scenario(with_failsafe({"kind": "px4"})).failsafe == PX4_HOLD_DEFAULTS
    assert parse_scenario(with_failsafe({"kind": "none"})).failsafe is None
    got = parse_scenario(with_failsafe({"kind": "simulator", "delay": 0.3, "jerk": 8}))
    assert got.failsafe == dataclasses.replace(SIMULATOR_HOLD, delay=0.3, jerk=8.0)
    over = parse_scenario(minimal(), overrides=["failsafe.kind=px4", "failsafe.spread=0.2"])
    assert over.failsafe == dataclasses.replace(PX4_HOLD_DEFAULTS, spread=0.2)


@pytest.mark.parametrize(
    ("table", "key", "expected", "got"),
    [
        ({"kind": "ardupilot"}, "failsafe.kind", 'one of "simulator" | "px4" | "none"',
         "ardupilot"),
        ({"kind": "simulator", "delay": -0.1}, "failsafe.delay", ">= 0", -0.1),
        ({"kind": "px4", "jerk": 0}, "failsafe.jerk", "> 0", 0),
        ({"kind": "px4", "horizontal": 3.0}, "failsafe.horizontal",
         "did you mean 'failsafe.horizontal_deceleration'?", None),
        ({"kind": "none", "spread": 0.1}, "failsafe.spread", 'no value with kind = "none"', 0.1),
        ({"delay": 0.3}, "failsafe.delay", 'no value with kind = "none"', 0.3),
    ],
)
def test_errors_name_key_value_and_expectation(
    table: dict[str, Any], key: str, expected: str, got: Any
) -> None:
    error = error_of(with_failsafe(table))
    assert (error.path, error.key) == ("scn.toml", key)
    assert expected in error.expected
    assert error.got == got


def test_the_cli_exits_2_naming_file_key_and_value(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "s.toml"
    path.write_text('name = "x"\nduration = 1.0\n[failsafe]\nkind = "px4"\nvertical_deceleration'
                    ' = -3.0\n[[drones]]\nstart = [0.0, 0.0, 0.0]\ngoal = [1.0, 0.0, 0.0]\n',
                    encoding="utf-8")
    assert main(["plan", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "failsafe.vertical_deceleration" in err and "-3" in err


def test_fleet_files_read_the_same_table(tmp_path: Path) -> None:
    from gcs.config.fleet import FleetConfigError, load_fleet_config

    text = ('[[vehicles]]\nurl = "udpin://0.0.0.0:14540"\nsystem_id = 1\n'
            'goal = [1.0, 0.0, 2.0]\n')
    plain = tmp_path / "fleet.toml"
    plain.write_text(text, encoding="utf-8")
    assert load_fleet_config(plain).scenario.failsafe is None
    px4 = tmp_path / "px4.toml"
    px4.write_text('[failsafe]\nkind = "px4"\ndelay = 0.5\n' + text, encoding="utf-8")
    expected = dataclasses.replace(PX4_HOLD_DEFAULTS, delay=0.5)
    assert load_fleet_config(px4).scenario.failsafe == expected
    bad = tmp_path / "bad.toml"
    bad.write_text('[failsafe]\nkind = "px5"\n' + text, encoding="utf-8")
    with pytest.raises(FleetConfigError) as info:
        load_fleet_config(bad)
    assert (info.value.path, info.value.key, info.value.got) == (str(bad), "failsafe.kind", "px5")
