"""`swarm-gcs plan`: through `gcs.cli.main.main(argv)` for real, on the ideal plant."""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import pytest

from gcs.cli import plan as plan_cli
from gcs.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
SEED_CUSTOM = ROOT / "config" / "scenarios" / "seed_custom.toml"
OUTPUTS = ("summary.json", "trajectories.csv", "trajectories.png", "separation.png")
SUMMARY_KEYS = {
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
}


def test_plan_flies_the_messages_through_the_scenarios_loss(tmp_path: Path) -> None:
    rc = main(["plan", str(SEED_CUSTOM), "--out", str(tmp_path),
               "--set", "network.loss=0.1", "--set", "network.seed=3"])
    assert rc == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["messages_lost"] > 0
    assert summary["uncertified"] == 0 and summary["violations"] == 0
    assert all(summary["reached"])


def test_plan_seed_custom(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(
        [
            "plan",
            str(SEED_CUSTOM),
            "--out",
            str(tmp_path),
            "--set",
            "planner.max_iterations=10",
        ]
    )
    assert rc == 0
    for name in OUTPUTS:
        assert (tmp_path / name).stat().st_size > 0, name
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert SUMMARY_KEYS <= set(summary)
    assert summary["scenario"] == "seed-custom"
    assert summary["drones"] == 5
    assert summary["duration"] == pytest.approx(10.0)
    assert summary["min_separation_required"] == 0.4
    assert summary["replans"] >= 1
    assert len(summary["goal_error"]) == len(summary["reached"]) == 5
    assert set(summary["plan_time_s"]) == {"p50", "p99", "max"}
    assert set(summary["admm_iterations"]) == {"mean", "max"}
    assert summary["admm_iterations"]["max"] <= 10  # the override reached the planner
    with (tmp_path / "trajectories.csv").open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == ["t", "drone", "x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az"]
    assert (len(rows) - 1) % 5 == 0 and len(rows) > 1
    assert (tmp_path / "trajectories.png").read_bytes().startswith(b"\x89PNG")
    out = capsys.readouterr().out
    assert "seed-custom" in out
    assert "min separation [m]" in out
    assert str(tmp_path) in out


def run_plan(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    rc = main(["plan", *argv])
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def test_missing_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "nope.toml"
    rc, err = run_plan([str(path), "--out", str(tmp_path / "out")], capsys)
    assert rc == 2
    assert f"{path}: <file>: expected a readable UTF-8 TOML file" in err
    assert not (tmp_path / "out").exists()


def test_malformed_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\nduration = [1.0\n', encoding="utf-8")
    rc, err = run_plan([str(path), "--out", str(tmp_path / "out")], capsys)
    assert rc == 2
    assert f"{path}: <toml>: expected valid TOML, got " in err
    assert not (tmp_path / "out").exists()


def test_invalid_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.toml"
    text = SEED_CUSTOM.read_text(encoding="utf-8").replace("horizon = 30 ", "horizon = 30.5 ")
    path.write_text(text, encoding="utf-8")
    rc, err = run_plan([str(path)], capsys)
    assert rc == 2
    assert f"{path}: planner.horizon: expected an integer, got 30.5" in err


def test_bad_override(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, err = run_plan([str(SEED_CUSTOM), "--set", "planner.horizn=20"], capsys)
    assert rc == 2
    assert (
        "<override>: planner.horizn: expected a known key (did you mean 'planner.horizon'?" in err
    )
    rc, err = run_plan([str(SEED_CUSTOM), "--set", "graph.kind=star"], capsys)
    assert rc == 2
    assert '<override>: graph.kind: expected one of "complete" | "none"' in err


def test_configure() -> None:
    parser = argparse.ArgumentParser()
    plan_cli.configure(parser)
    args = parser.parse_args(["s.toml", "--set", "a.b=1", "--set", "duration=5", "--out", "d"])
    assert args.scenario == Path("s.toml")
    assert args.out == Path("d")
    assert args.overrides == ["a.b=1", "duration=5"]
    assert parser.parse_args(["s.toml"]).overrides == []
    assert parser.parse_args(["s.toml"]).out is None


def test_summary_table_renders() -> None:
    from rich.console import Console

    summary = {
        "scenario": "x",
        "drones": 2,
        "duration": 1.0,
        "min_separation": None,
        "min_separation_required": 0.4,
        "violations": 0,
        "goal_error": [],
        "reached": [],
        "replans": 0,
        "plan_time_s": {"p50": None, "p99": None, "max": None},
        "admm_iterations": {"mean": None, "max": None},
        "fallbacks": 0,
        "uncertified": 2,
        "messages_lost": 31,
    }
    console = Console(record=True, width=100)
    console.print(plan_cli.summary_table(summary))
    text = console.export_text()
    assert "duration [s]" in text  # units survive rich markup
    assert "replan wall time [ms]" in text
    assert "uncertified (drone-rounds)" in text and "messages lost" in text and "31" in text
