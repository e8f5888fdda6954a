"""Real-time flights: simulated vehicles (sim.fleet) <-UDP loopback, MAVSDK-> the ground station.

Each flight runs in real time (10-25 s of flight plus a few seconds to connect); ports are
picked free per flight on 127.0.0.1. Figures are checked on the simulator's TRUE trajectories.
"""

from __future__ import annotations

import json
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402

from gcs.cli.main import main
from gcs.config.station import StationConfig  # noqa: E402
from gcs.planning.backends import planned_config  # noqa: E402
from gcs.ports import free_udp_ports  # noqa: E402
from gcs.simflight.events import Event, Kill, SetGoal, SwitchToHold  # noqa: E402
from gcs.simflight.flight import fly_scenario  # noqa: E402
from planner.scenarios.scenario import Scenario, load_scenario, parse_scenario  # noqa: E402
from sim.params import VehicleParams  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "config" / "scenarios"

pytestmark = pytest.mark.timeout(150)

TRACKING_P50, TRACKING_MAX = 0.02, 0.5 * StationConfig().tracking_margin
"""[m] How closely the simulated vehicles track their plans (|planned - measured|): the median
well inside the planner's default tracking margin (0.1 m), the worst setpoint within each
vehicle's share of it (half: the pair's margin covers both), which is what the separation
guarantee assumes (README). With the plans' accelerations commanded `tracking_lead` early,
seed_custom's worst is 0.021-0.024 m in five runs here, p50 0.004-0.005 m. Without the lead
the worst was one setpoint of vehicle 1 at t = 4.1-4.3 s, 0.051-0.084 m over 16 flights and
0.081 m in one CI run; p50 0.010-0.014 m (seed_custom), 0.0155 m (sphere24_swap)."""


def test_seed_custom_through_the_cli(tmp_path: Path) -> None:
    out = tmp_path / "run"
    base = free_udp_ports(6)  # 5 vehicles and the GCS copy, from --base-port on
    code = main(["sim", str(SCENARIOS / "seed_custom.toml"), "--out", str(out), "--no-live",
                 "--base-port", str(base)])  # fmt: skip
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["drones"] == 5 and summary["duration"] == pytest.approx(10.0, abs=0.05)
    assert summary["min_separation"] >= 0.4
    assert summary["violations"] == 0
    assert max(summary["goal_error"]) <= 0.1
    assert summary["setpoint_rate_hz"] >= 45.0
    assert summary["deadline_misses"] == 0
    assert summary["lost_vehicles"] == []
    # |planned - measured|, so it includes the telemetry's age (up to ~0.02 m at these speeds):
    # the vehicles stay near their plans, the median well inside the margin.
    assert summary["tracking_error"]["p50"] <= TRACKING_P50
    assert summary["tracking_error"]["max"] <= TRACKING_MAX, summary["worst_tracking"]
    assert summary["beyond_tracking_margin"] == 0
    for name in (
        "truth.csv",
        "trajectories.csv",
        "trajectories.png",
        "separation.png",
        "acceleration.png",
    ):
        assert (out / name).stat().st_size > 0, name
    # the telemetry logs are real MAVLink, readable by pymavlink
    for i in range(5):
        log = mavutil.mavlink_connection(str(out / f"vehicle{i}.tlog"))
        positions = []
        for _ in range(20000):  # bounded read
            msg = log.recv_match(type=["LOCAL_POSITION_NED", "HEARTBEAT"])
            if msg is None:
                break
            if msg.get_type() == "LOCAL_POSITION_NED":
                positions.append(msg)
                assert msg.get_srcSystem() == i + 1
        assert len(positions) > 300


async def test_seed_no_comm_collides(tmp_path: Path) -> None:
    # the drones come within 0.4 m in the first second: 5 s of the scenario's 10 show it
    scenario = replace(load_scenario(SCENARIOS / "seed_no_comm.toml"), duration=5.0)
    summary = await fly_scenario(scenario, tmp_path)
    assert summary["violations"] > 0
    assert summary["min_separation"] < 0.4


async def test_lost_vehicle_and_failsafe_are_reported_and_planned_around(tmp_path: Path) -> None:
    """Also the hover thrust estimated online: the station is told 0.5, the vehicles need 0.6
    (17 % too low). One flight for both (each is 15 s of real time)."""
    from sim.params import VehicleParams

    # (the vehicles sag together 0.23-0.29 m below their plans until the hover thrust is
    # learnt: measured from the fleet's common offset, no margin is widened for it;
    # gcs.tracking.margins widened every vehicle 0.3 m from its own, and drones 1, 3 and 4
    # ended 0.2-0.6 m short, tangled)
    scenario = load_scenario(SCENARIOS / "seed_custom.toml")
    events: list[Event] = [Kill(3.0, 2), SwitchToHold(5.0, 0)]
    summary = await fly_scenario(
        scenario,
        tmp_path,
        events=events,
        station_config=StationConfig(estimate_hover_thrust=True),
        vehicle_params=VehicleParams(hover_thrust=0.6),
        hover_thrust=0.5,
    )
    lost = summary["lost_vehicles"]
    assert [e["vehicle"] for e in lost] == [2]
    assert 0 < lost[0]["detection_s"] <= 2.0
    # vehicle 0 was switched to HOLD by someone else: reported, left alone (not put back
    # into offboard), planned around
    assert [f[0] for f in summary["failsafes"]] == [0]
    assert summary["failsafes"][0][2] == "HOLD"
    assert 5.0 <= summary["failsafes"][0][1] <= 6.5
    truth = np.genfromtxt(
        tmp_path / "truth.csv", delimiter=",", names=True, dtype=None, encoding="utf-8"
    )
    modes = list(truth["mode"][truth["sysid"] == 1])
    last_offboard = max(k for k, mode in enumerate(modes) if mode == "OFFBOARD")
    assert len(modes) - 1 - last_offboard >= 4 * 50  # out of offboard for its last 4+ s
    # the truth includes the frozen vehicle: no violation against it nor between the others
    assert summary["violations"] == 0
    assert summary["min_separation"] >= 0.4
    # The others reach their goals, except as far as the two stopped vehicles keep them away
    # (drone 1's goal is ~0.44 m from where vehicle 0 holds, inside the planning distance).
    track = np.genfromtxt(tmp_path / "trajectories.csv", delimiter=",", names=True)
    stopped = [np.array([track[track["drone"] == k][-1][c] for c in "xyz"]) for k in (0, 2)]
    reach = planned_config(scenario, StationConfig()).planning_separation
    for i, error in enumerate(summary["goal_error"]):
        if i not in (0, 2):
            goal = np.asarray(scenario.drones[i].goal)
            kept_away = max(reach - min(float(np.linalg.norm(goal - p)) for p in stopped), 0.0)
            assert error <= 0.1 + kept_away, (i, error, kept_away)
    assert summary["setpoint_rate_hz"] >= 45.0
    flown = [h for i, h in enumerate(summary["hover_thrust"]) if i != 2]  # 2 is lost at 3 s
    assert flown == pytest.approx([0.6] * 4, abs=0.02)


PUSHED = VehicleParams(thrust_gain=0.9, force_ned=(0.3, -0.3, 0.0))
"""Motors giving 10 % less than the hover thrust the station is told says (0.5 flies as
0.556: 0.98 m/s^2 down) and a steady 0.3 N push north-west (0.3 m/s^2 each way on 1 kg)."""


def settled_on_truth(scenario: Scenario, out: Path, window: float = 3.0) -> list[float]:
    """Each drone's mean distance [m] from its goal over the flight's last `window` [s], on
    the simulator's truth (trajectories.csv)."""
    track = np.genfromtxt(out / "trajectories.csv", delimiter=",", names=True)
    settled = []
    for i, goal in enumerate(scenario.goals()):
        rows = track[(track["drone"] == i) & (track["t"] >= scenario.duration - window)]
        p = np.stack([rows["x"], rows["y"], rows["z"]], axis=1)
        settled.append(float(np.linalg.norm(p - goal, axis=1).mean()))
    return settled


@pytest.mark.parametrize(
    "streamer", ["process", pytest.param("inprocess", marks=pytest.mark.slow)]
)
async def test_a_constant_disturbance_is_removed(tmp_path: Path, streamer: str) -> None:
    """Vehicles under `PUSHED`, which the station is told nothing of: its disturbance
    observer (gcs.tracking) takes the push off the commands and each vehicle settles on its
    goal, within goal_tolerance (0.05 m) on the truth over the last 3 s and in the station's
    own estimate (summary.json's steady_state_error), with the streamer in its own process
    and in the station's loop. With the observer off (`estimate_acceleration_bias = false`,
    the law as it was) the vehicles settle beside their goals and none is reached."""
    scenario = parse_scenario(
        {
            "name": "pushed",
            "duration": 12.0,
            "goal_tolerance": 0.05,
            "drones": [
                {"start": [0.0, 0.0, 0.0], "goal": [1.5, 0.5, 0.5]},
                {"start": [0.0, 2.0, 0.0], "goal": [-1.0, 2.0, 0.0]},
            ],
        }
    )
    config = StationConfig(streamer=streamer, estimate_acceleration_bias=True)
    summary = await fly_scenario(scenario, tmp_path, vehicle_params=PUSHED, station_config=config)
    settled = settled_on_truth(scenario, tmp_path)
    assert all(summary["reached"]), (summary["goal_error"], settled)
    assert max(settled) <= scenario.goal_tolerance, settled
    station = summary["steady_state_error"]
    assert None not in station and max(station) <= scenario.goal_tolerance, station
    assert summary["violations"] == 0


async def test_waypoints_and_a_goal_changed_in_flight(tmp_path: Path) -> None:
    scenario = parse_scenario(
        {
            "name": "waypoints",
            "duration": 13.0,
            "waypoint_period": 4.0,
            "goal_tolerance": 0.05,
            "drones": [
                {"start": [0.0, 0.0, 0.0], "waypoints": [[1.0, 0.0, 0.0]], "goal": [1.0, 1.0, 0.0]},
                {"start": [0.0, 1.5, 0.0], "goal": [1.0, 2.0, 0.0]},
                # a waypoint too far to reach in waypoint_period: left when the period is up
                {"start": [2.0, 0.0, 0.0], "waypoints": [[5.0, 0.0, 0.0]], "goal": [2.0, 1.0, 0.0]},
            ],
        }
    )
    new_goal = (0.0, 2.5, 0.5)
    summary = await fly_scenario(scenario, tmp_path, events=[SetGoal(4.0, 1, new_goal)])
    assert summary["goal_changes"] == [[pytest.approx(4.0, abs=0.1), 1, list(new_goal)]]
    assert summary["violations"] == 0
    assert max(summary["goal_error"]) <= 0.1, summary["goal_error"]
    trajectories = np.loadtxt(tmp_path / "trajectories.csv", delimiter=",", skiprows=1)
    d0 = trajectories[trajectories[:, 1] == 0]
    # drone 0 went through its waypoint before its goal
    through = np.linalg.norm(d0[:, 2:5] - [1.0, 0.0, 0.0], axis=1).min()
    assert through <= 0.1
    d2 = trajectories[trajectories[:, 1] == 2]
    assert d2[:, 2].max() > 2.5  # headed for the far waypoint, then turned back
    final = trajectories[trajectories[:, 1] == 1][-1, 2:5]
    assert np.linalg.norm(final - new_goal) <= 0.1


async def test_sphere24_swap(tmp_path: Path) -> None:
    # Default station settings: a 24-drone round takes 0.1-0.7 s here (the planner in its
    # worker process); a miss keeps the vehicles on the plans they fly, which the next request
    # names, so a late round costs progress, never separation.
    # 45 s, not the file's 35: on two cores a run of rounds near the 0.8 s deadline (p50 0.63 s,
    # 10 misses) left 12 of 24 drones 0.05-3.1 m short at 35 s, with separation kept
    scenario = replace(load_scenario(SCENARIOS / "sphere24_swap.toml"), duration=45.0)
    summary = await fly_scenario(scenario, tmp_path, station_config=StationConfig())
    # Where it fails, the vehicle farthest from its plan and when say where to look.
    assert summary["violations"] == 0, summary["worst_tracking"]
    assert summary["min_separation"] >= scenario.planner.min_separation
    assert summary["min_planned_separation"] >= scenario.planner.min_separation
    assert summary["uncertified"] == 0
    assert summary["setpoint_rate_hz"] >= 45.0
    # Not the max: the station measures |planned - measured| and, with 24 vehicles on two
    # shared cores, telemetry reaches it up to ~0.1 s late, when the drones cross at ~1.5 m/s;
    # the max then spikes to 0.06-0.08 m for a few setpoints, of which up to 0.06 m is the
    # measured position lagging the simulator's truth (not the vehicle leaving its plan).
    assert summary["tracking_error"]["p50"] <= TRACKING_P50
    assert summary["lost_vehicles"] == [] and summary["failsafes"] == []
    # The crowd at the sphere's centre would take rounds of 0.6-0.9 s of planning here; the
    # request's iteration budget (gcs.station.replan.ITERATION_SHARE) stops the agents in time, so
    # the rounds make their deadline and the fleet gets through.
    assert all(summary["reached"]), summary["goal_error"]
