"""Scenario files at the command line: `swarm-gcs vehicles SCENARIO` reads the scenario with the
planner's reader and spawns the simulator's vehicles at its starts; bad scenarios and bad
`--set` values exit 2 naming the key."""

from __future__ import annotations

import argparse
import csv
import socket
from pathlib import Path

import pytest

from gcs.cli import vehicles as vehicles_cli
from gcs.cli.main import main
from sim import cli as sim_cli
from sim.spawns import spawns_from_starts

ROOT = Path(__file__).resolve().parents[1]
TWO_DRONES = (
    'name = "t"\nduration = 1.0\n'
    "[[drones]]\nstart = [1.0, 2.0, 3.0]\ngoal = [0, 0, 1]\n"
    "[[drones]]\nstart = [-1, 0.5, 1]\ngoal = [0, 0, 2]\n"
)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    vehicles_cli.configure(parser)
    return parser.parse_args(argv)


def test_starts_fleet_frame_to_ned() -> None:
    starts = [[1.0, 2.0, 3.0], [-1.0, 0.5, 1.0]]
    spawns = spawns_from_starts(starts)
    assert [s.position_ned for s in spawns] == [(1.0, 2.0, -3.0), (-1.0, 0.5, -1.0)]
    assert all(s.airborne for s in spawns)
    assert not any(s.airborne for s in spawns_from_starts(starts, airborne=False))
    raised = spawns_from_starts(starts, origin_altitude=2.0)
    assert [s.position_ned for s in raised] == [(1.0, 2.0, -5.0), (-1.0, 0.5, -3.0)]


def test_vehicles_spawn_at_the_scenario_starts(tmp_path: Path) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(TWO_DRONES)
    log = tmp_path / "truth.csv"
    argv = ["vehicles", str(scenario), "--base-port", str(_free_port()), "--duration", "0.3",
            "--truth-log", str(log), "--origin-altitude", "0.5"]
    assert main(argv) == 0
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    first = {r["sysid"]: r for r in reversed(rows)}  # each vehicle's first row
    assert [(float(r["x"]), float(r["y"]), float(r["z"])) for r in map(first.get, "12")] == [
        pytest.approx((1.0, 2.0, -3.5), abs=1e-3),
        pytest.approx((-1.0, 0.5, -1.5), abs=1e-3),
    ]


def test_count_still_needs_no_scenario(tmp_path: Path) -> None:
    log = tmp_path / "truth.csv"
    argv = ["vehicles", "--count", "2", "--base-port", str(_free_port()), "--duration", "0.2",
            "--truth-log", str(log), "--spawn", "ground"]
    assert main(argv) == 0
    with open(log, newline="") as f:
        assert {r["sysid"] for r in csv.DictReader(f)} == {"1", "2"}


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (TWO_DRONES.replace("[1.0, 2.0, 3.0]", "[1, 2]"), "bad.toml: drones[0].start: expected"),
        ("[[drones]\n", "bad.toml: <toml>: expected valid TOML"),
        ('name = "t"\n', "bad.toml: duration: expected a number > 0 (required)"),
        (TWO_DRONES.replace("[1.0, 2.0, 3.0]", "[1.0, 2.0, -1.0]"), "the ground is z = 0"),
    ],
)
def test_bad_scenario_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, message: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert vehicles_cli.run(_parse([str(path)])) == 2
    err = capsys.readouterr().err
    assert err.startswith("swarm-gcs vehicles: ") and message in err


def test_missing_scenario_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert vehicles_cli.run(_parse([str(tmp_path / "nope.toml")])) == 2
    assert "nope.toml: <file>: expected a readable UTF-8 TOML file" in capsys.readouterr().err


def test_the_simulator_alone_reads_no_scenario(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "s.toml"
    path.write_text(TWO_DRONES)
    assert sim_cli.run(_parse([str(path)])) == 2
    assert "the simulator reads no scenario files" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["-0.1", "1.5", "nan", "lots"])
def test_bad_network_loss_exits_2(capsys: pytest.CaptureFixture[str], value: str) -> None:
    seed = ROOT / "config" / "scenarios" / "seed_custom.toml"
    assert main(["plan", str(seed), "--set", f"network.loss={value}"]) == 2
    err = capsys.readouterr().err
    assert "<override>: network.loss: expected a finite number >= 0 and <= 1, got " in err
