"""Planner agents as separate processes (`swarm-gcs agent`) over zenoh on loopback."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from gcs.cli.main import main
from gcs.planning.agent_processes import NICENESS, loopback_fleet
from planner.mpc import fly_ideal
from planner.scenarios.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SEED = ROOT / "config" / "scenarios" / "seed_custom.toml"


def read_csv(path: Path) -> np.ndarray:
    return np.genfromtxt(path, delimiter=",", skip_header=1)


def test_plan_with_agent_processes_gives_the_in_process_plans(tmp_path: Path) -> None:
    assert main(["plan", str(SEED), "--out", str(tmp_path / "here")]) == 0
    assert main(["plan", str(SEED), "--planners", "processes",
                 "--out", str(tmp_path / "agents")]) == 0
    here = json.loads((tmp_path / "here" / "summary.json").read_text())
    agents = json.loads((tmp_path / "agents" / "summary.json").read_text())
    assert agents["admm_iterations"] == here["admm_iterations"]
    assert agents["violations"] == 0 and all(agents["reached"])
    a = read_csv(tmp_path / "here" / "trajectories.csv")
    b = read_csv(tmp_path / "agents" / "trajectories.csv")
    assert a.shape == b.shape
    assert np.abs(a - b).max() <= 1e-6


def wait_until(condition, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end and not condition():
        time.sleep(0.02)
    return bool(condition())


def test_a_killed_agent_holds_its_vehicle_and_rejoins_when_restarted(tmp_path: Path) -> None:
    scenario = load_scenario(SEED, overrides=["duration=12.0"])
    fleet, processes = loopback_fleet(scenario.planner, "kill", scenario.size, budget=3.0,
                                      log_dir=tmp_path)
    killed, back = 3, 6  # after these replans, agent 2 is killed / restarted

    def progress(done: int, total: int) -> None:
        if done == killed:
            processes.kill_group(2)
            assert wait_until(lambda: 2 not in fleet.alive(), 10.0)
        elif done == back:
            processes.start_group(2)
            fleet.wait_for_agents([2], timeout=60.0)

    try:
        processes.start()
        fleet.wait_for_agents(timeout=60.0)
        # The agents yield the CPU to the station (and to the vehicles' setpoints).
        lower = min(os.getpriority(os.PRIO_PROCESS, 0) + NICENESS, 19)
        assert [os.getpriority(os.PRIO_PROCESS, p.pid)
                for p in processes.processes.values()] == [lower] * scenario.size
        flight = fly_ideal(scenario, progress=progress, planner=fleet)
    finally:
        processes.stop()
        fleet.close_blocking()
    plans = flight.fleet_plans
    assert all(fp.plans[2] is None for fp in plans[killed:back])  # no agent: holds
    assert all(fp.plans[2] is not None for fp in plans[back:])  # rejoined
    assert all(p is not None for fp in plans for i, p in enumerate(fp.plans) if i != 2)
    # while it held, its vehicle flew its last plan to rest
    last = plans[killed - 1].plans[2]
    assert last is not None
    t_hold = np.searchsorted(flight.t, back * scenario.planner.replan_period)
    assert np.allclose(flight.positions[t_hold - 1, 2], last.positions[-1], atol=1e-9)
    # nobody came closer than the minimum separation, and everyone reached its goal
    p = flight.positions
    gaps = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    gaps[:, np.arange(5), np.arange(5)] = np.inf
    assert gaps.min() >= scenario.planner.min_separation - 1e-6
    errors = np.linalg.norm(p[-1] - scenario.goals(), axis=1)
    assert (errors <= scenario.goal_tolerance).all(), errors


@pytest.mark.timeout(150)
def test_sim_with_agent_processes_flies_without_violation(tmp_path: Path) -> None:
    out = tmp_path / "run"
    code = main(["sim", str(SEED), "--planners", "processes", "--out", str(out), "--no-live"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["violations"] == 0 and summary["min_separation"] >= 0.4
    assert max(summary["goal_error"]) <= 0.1
    assert summary["replans"] - summary["deadline_misses"] >= 8  # the agents' plans flew
    assert sorted(p.name for p in (out / "agents").iterdir()) == [
        f"agent-{i}.log" for i in range(5)
    ]
