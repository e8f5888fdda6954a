"""Onboard execution in the simulator: one companion process per drone flies its own vehicle,
the station supervises over zenoh (gcs.onboard, `swarm-gcs sim --execution onboard`).

Each flight is real time on loopback (a zenoh router process, five companion processes, the
simulated fleet's process). The figures are checked on the simulator's truth (truth.csv, read
here, not through the planner or the station): the separation of every pair of vehicles at
every truth sample, the vehicles' speeds.
"""

from __future__ import annotations

import asyncio
import csv
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from gcs.config.station import StationConfig
from gcs.simflight.onboard_flight import (
    KillCompanion,
    RestartCompanion,
    StationOutage,
    fly_onboard,
)
from planner.scenarios.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[1]
SEED = ROOT / "config" / "scenarios" / "seed_custom.toml"

pytestmark = pytest.mark.timeout(240)


def truth(out: Path, size: int, sim_offset: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Station times (K,), NED positions and velocities (K, M, 3) of the samples at which the
    simulator logged every vehicle."""
    rows: dict[float, dict[int, list[float]]] = {}
    with open(out / "truth.csv") as f:
        for row in csv.DictReader(f):
            rows.setdefault(float(row["t"]), {})[int(row["sysid"]) - 1] = [
                float(row[k]) for k in ("x", "y", "z", "vx", "vy", "vz")]
    times = sorted(t for t, group in rows.items() if len(group) == size)
    data = np.array([[rows[t][i] for i in range(size)] for t in times])
    return np.array(times) - sim_offset, data[..., :3], data[..., 3:]


def min_truth_separation(p: np.ndarray) -> float:
    return float(min(pdist(sample).min() for sample in p))


def fly(scenario: Scenario, out: Path, **kwargs: Any) -> dict[str, Any]:
    summary = asyncio.run(fly_onboard(scenario, out, **kwargs))
    assert json.loads((out / "summary.json").read_text())["onboard"] == summary["onboard"]
    return summary


ONBOARD_DURATION = 20.0
"""[s] seed_custom's flight onboard: the seed's 10 s left a drone 0.03-0.05 m from its goal
(tolerance 0.05 m) in one flight here (five companions on two cores plan a round in
0.2-0.45 s against 0.03 s in one process, with fewer iterations and more fallbacks); the
restarted companion flies again from about 10 s, and while its drone was silent the others
planned round where its failsafe may have taken it (at 16 s one flight in six left drones
0, 1 and 2 0.09-0.26 m short)."""
RESTARTED = 2


@pytest.fixture(scope="module")
def outage(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict[str, Any], Path]:
    """seed_custom, the station gone from t = 2 s to 5 s (its liveliness token withdrawn, no
    orders), then back: it re-attaches from the companions' reports. Companion 2 is killed
    at t = 3 s (its vehicle's failsafe holds it) and started afresh 1 s later, as a service
    manager restarts a crashed process, while the station is away: the new one connects to
    its vehicle in the air, waits for the station's order, does not take off again, joins
    the rounds in progress and flies its vehicle to its goal."""
    out = tmp_path_factory.mktemp("onboard-outage")
    scenario = replace(load_scenario(SEED), duration=ONBOARD_DURATION)
    events = [StationOutage(2.0, 3.0), RestartCompanion(3.0, RESTARTED, 1.0)]
    return fly(scenario, out, onboard_events=events), out


def test_seed_custom_flies_onboard_through_a_station_outage(
    outage: tuple[dict[str, Any], Path],
) -> None:
    summary, out = outage
    m = summary["drones"]
    t, p, _ = truth(out, m, summary["sim_offset_s"])
    flying = (t >= 0) & (t <= ONBOARD_DURATION)
    assert min_truth_separation(p[flying]) >= 0.4
    assert summary["violations"] == 0
    assert all(summary["reached"]), summary["goal_error"]
    assert summary["onboard"]["station_outages"][0][0] == pytest.approx(2.0, abs=0.1)
    # every companion saw the station go and come back, kept flying, and stopped cleanly
    for i in range(m):
        log = (out / f"companion{i}.log").read_text()
        if i != RESTARTED:
            assert "the station is gone" in log and "the station is here" in log, i
            # its silent neighbour planned around where its failsafe may have flown it
            assert f"drone {RESTARTED} silent for" in log, i
    assert summary["onboard"]["companion_exit_codes"] == [0] * m
    # the restarted one (its log is the second process's): back in the air without a take-off
    assert summary["onboard"]["restarted_companions"] == {
        str(RESTARTED): pytest.approx(4.0, abs=0.3)}
    log = (out / f"companion{RESTARTED}.log").read_text()
    assert "taking off" not in log and "taking_off" not in log and "-> offboard" in log
    assert summary["replans"] >= 10  # a replan a second, the outage included


def test_a_killed_companion_brakes_its_vehicle_and_the_others_fly_around_it_then_hold(
    tmp_path: Path,
) -> None:
    """Companion 0 killed (SIGKILL with its MAVSDK server, as a crashed companion computer)
    at t = 2.5 s: its vehicle's failsafe brakes it, the others plan around it. Then the
    station goes at t = 6 s with on_station_loss = "hold": every vehicle comes to rest."""
    scenario = replace(load_scenario(SEED), duration=10.0)
    station = StationConfig(on_station_loss="hold")
    summary = fly(scenario, tmp_path, station_config=station,
                  onboard_events=[KillCompanion(2.5, 0), StationOutage(6.0, 3.0)])
    m = summary["drones"]
    t, p, v = truth(tmp_path, m, summary["sim_offset_s"])
    flown = t >= 0
    assert min_truth_separation(p[flown]) >= 0.4
    assert summary["onboard"]["killed_companions"] == {"0": pytest.approx(2.5, abs=0.1)}
    # vehicle 0 stopped short of its goal (it was half way) and stayed at rest
    speed = np.linalg.norm(v, axis=-1)
    assert speed[t >= 5.0, 0].max() < 0.1
    # the station's loss held every other vehicle within a few seconds
    assert speed[t >= 8.5].max() < 0.1, speed[t >= 8.5].max(axis=0)
    for i in range(1, m):
        assert "the station is gone" in (tmp_path / f"companion{i}.log").read_text()
    assert summary["onboard"]["companion_exit_codes"][1:] == [0] * (m - 1)

