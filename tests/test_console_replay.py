"""A run directory read back for the console's replay: samples kept are the CSV's rows, flight
modes come from truth.csv at station time, closest pairs and the separation so far are the
flown ones; a directory that cannot be replayed is a clear error (exit 2)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli.main import main
from gcs.console.replay import REPLAY_PERIOD, load_replay
from gcs.exceptions import RunDirectoryError
from gcs.results.summary import write_trajectories_csv


def write_run(out: Path, offset: float = 7.25) -> tuple[np.ndarray, np.ndarray]:
    """Three drones at 50 Hz for 4 s: 0 and 1 0.2 m apart at t = 2 s; 2 far away."""
    t = np.arange(0, 4.0001, 0.02)
    p = np.zeros((len(t), 3, 3))
    p[:, 0, 1] = -0.1 - 0.45 * np.abs(t - 2.0)
    p[:, 1, 1] = 0.1 + 0.45 * np.abs(t - 2.0)
    p[:, 2] = [5.0, 5.0, 1.0]
    write_trajectories_csv(out / "trajectories.csv", t, p, np.zeros_like(p), np.zeros_like(p))
    summary = {"scenario": "synthetic", "min_separation_required": 0.4, "violations": 0,
               "goals": [[0, 1, 0], [0, -1, 0], [5, 5, 1]], "sim_offset_s": offset,
               "operator_commands": [[1.0, "hold", 2, "hold"]], "replans": 4}  # fmt: skip
    (out / "summary.json").write_text(json.dumps(summary))
    with (out / "truth.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["t", "sysid", "mode"])
        for k in range(0, len(t), 5):
            for i in range(3):
                mode = "HOLD" if i == 2 and t[k] >= 1.0 else "OFFBOARD"
                w.writerow([f"{t[k] + offset:.3f}", i + 1, mode])
    return t, p


def test_the_replay_keeps_rows_of_the_csv_with_their_modes_and_pairs(tmp_path: Path) -> None:
    t, p = write_run(tmp_path)
    payload = load_replay(tmp_path).payload
    kept = np.asarray(payload["t"])
    assert kept[0] == 0.0 and kept[-1] == pytest.approx(4.0)
    assert np.all(np.diff(kept) >= REPLAY_PERIOD - 1e-6) and len(kept) >= 40
    rows = np.searchsorted(t, kept - 1e-9)
    assert np.allclose(t[rows], kept, atol=1e-6)
    assert np.allclose(np.asarray(payload["positions"], float), p[rows], atol=6e-4)
    modes = payload["modes"]
    for k, tk in enumerate(kept):
        assert modes[k][:2] == ["OFFBOARD", "OFFBOARD"]
        assert modes[k][2] == ("HOLD" if tk >= 1.0 + 0.1 else modes[k][2])
    assert modes[kept.tolist().index(0.5)][2] == "OFFBOARD"
    closest = payload["closest"]
    assert all(c[:2] == [0, 1] for c in closest)
    at_2 = kept.tolist().index(2.0)
    assert closest[at_2][2] == pytest.approx(0.2, abs=1e-3)
    so_far = payload["min_so_far"]
    assert so_far == sorted(so_far, reverse=True) and so_far[at_2 - 1] > 0.2
    assert so_far[at_2] == so_far[-1] == pytest.approx(0.2, abs=1e-3)
    assert payload["goals"][2] == [5, 5, 1] and payload["figures"]["replans"] == 4
    assert payload["events"] == [
        {"seq": 1, "t": 1.0, "level": "warning", "text": "operator hold: vehicle 2: hold"}
    ]
    json.loads(load_replay(tmp_path).json)


def test_a_run_without_truth_or_offset_replays_positions_only(tmp_path: Path) -> None:
    write_run(tmp_path)
    (tmp_path / "truth.csv").unlink()
    assert load_replay(tmp_path).payload["modes"] is None


def test_a_directory_that_cannot_be_replayed_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(RunDirectoryError, match="summary.json: expected the summary.json"):
        load_replay(tmp_path)
    write_run(tmp_path)
    (tmp_path / "trajectories.csv").write_text("t,drone,x,y,z\n0,0,1,2,3\n0,2,1,2,3\n")
    with pytest.raises(RunDirectoryError, match="expected one row per drone"):
        load_replay(tmp_path)
    assert main(["view", str(tmp_path / "nope")]) == 2
    assert "nope/summary.json: expected the summary.json" in capsys.readouterr().err
