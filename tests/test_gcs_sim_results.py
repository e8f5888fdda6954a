"""`swarm-gcs sim`'s results from known truth rows and a known station log, without flying:
frames, the setpoint rate, the lost-vehicle report, the summary keys and the files."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from gcs.exceptions import GcsError
from gcs.simflight.events import EventLog
from gcs.simflight.results import (
    SimFlight,
    cpu_usage,
    resample_hold,
    setpoint_rate,
    truth_arrays,
    write_sim_results,
)
from gcs.station.ground_station import LostEvent, StationLog
from gcs.tracking.settling import GoalSettling
from planner.scenarios.scenario import parse_scenario

OFFSET = np.array([0.0, 0.0, -2.0])  # every vehicle's NED origin 2 m below the fleet origin


def truth_row(t: float, sysid: int, ned: tuple[float, float, float], v_ned=(0.0, 0.0, 0.0)):
    return (t, sysid, *ned, *v_ned, 0.0, 0.0, 0.0, 0.5, "OFFBOARD", 1)


def test_truth_arrays_are_in_the_fleet_frame_and_keep_only_complete_times() -> None:
    rows = [
        truth_row(0.0, 1, (1.0, 2.0, -3.0), (0.1, 0.2, -0.3)),
        truth_row(0.0, 2, (0.0, 0.0, -2.0)),
        truth_row(0.02, 1, (1.0, 2.0, -3.5)),  # vehicle 2 has no row at 0.02: dropped
        truth_row(0.04, 2, (0.5, 0.0, -2.0)),
        truth_row(0.04, 1, (1.0, 2.0, -4.0), (0.0, 0.0, -1.0)),
    ]
    t, positions, velocities = truth_arrays(rows, 2, OFFSET)
    np.testing.assert_allclose(t, [0.0, 0.04])
    # NED (n, e, d) with the origin 2 m below: fleet (n, e, -d - 2)
    np.testing.assert_allclose(positions[0], [[1.0, 2.0, 1.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(positions[1], [[1.0, 2.0, 2.0], [0.5, 0.0, 0.0]])
    np.testing.assert_allclose(velocities[0, 0], [0.1, 0.2, 0.3])
    np.testing.assert_allclose(velocities[1, 0], [0.0, 0.0, 1.0])
    empty_t, empty_p, _ = truth_arrays([], 2, OFFSET)
    assert empty_t.shape == (0,) and empty_p.shape == (0, 2, 3)


def test_resample_hold() -> None:
    values = [(1.0, 0.0, 0.0), (2.0, 0.0, 0.0)]
    held = resample_hold([0.1, 0.3], values, np.array([0.0, 0.1, 0.2, 0.3, 0.5]))
    np.testing.assert_allclose(held[:, 0], [0.0, 1.0, 1.0, 2.0, 2.0])
    np.testing.assert_allclose(resample_hold([], [], np.array([0.0, 1.0])), np.zeros((2, 3)))


def test_setpoint_rate_is_the_slowest_vehicle_still_flown_inside_the_flight() -> None:
    log = StationLog(
        setpoint_times=[
            list(np.arange(0.0, 2.0, 0.02)),  # 50 Hz over [0, 2)
            [-0.5, *np.arange(0.0, 2.0, 0.025), 2.5],  # 40 Hz inside, one before, one after
            [0.0],  # a killed vehicle: skipped
        ]
    )
    assert setpoint_rate(log, 2.0, skip={2}) == pytest.approx(40.0)
    assert setpoint_rate(log, 2.0, skip={1, 2}) == pytest.approx(50.0)
    assert setpoint_rate(log, 2.0, skip={0, 1, 2}) is None


def test_cpu_usage() -> None:
    cpu = cpu_usage(1.5, 3.0, 0.25, 0.2, 0.6)
    assert list(cpu) == [
        "process_fraction_of_one_core", "streamer_process_fraction_of_one_core",
        "sim_process_fraction_of_one_core", "cores", "sim_skipped_s",
    ]  # fmt: skip
    assert cpu["process_fraction_of_one_core"] == 0.5 and cpu["sim_skipped_s"] == 0.25
    assert cpu["streamer_process_fraction_of_one_core"] == pytest.approx(0.2)
    assert cpu["sim_process_fraction_of_one_core"] == 0.2
    assert cpu["cores"] >= 1


def two_drone_flight(duration: float = 1.0) -> SimFlight:
    """Drone 0 flies 1 m north in `duration` s, drone 1 hovers 1 m east and is killed at 0.5 s
    (declared lost at 0.8 s); truth at 50 Hz from 0.1 s before the flight (sim time = station
    time + 10 s) to 0.1 s after."""
    scenario = parse_scenario(
        {
            "name": "known",
            "duration": duration,
            "goal_tolerance": 0.05,
            "drones": [
                {"start": [0.0, 0.0, 0.0], "goal": [1.0, 0.0, 0.0]},
                {"start": [0.0, 1.0, 0.0], "goal": [0.0, 1.0, 0.0]},
            ],
        }
    )
    sim_offset = 10.0
    rows = []
    for t in np.arange(-0.1, duration + 0.1 + 1e-9, 0.02):
        x = float(np.clip(t / duration, 0.0, 1.0))
        rows.append(truth_row(round(t + sim_offset, 6), 1, (x, 0.0, -2.0)))
        rows.append(truth_row(round(t + sim_offset, 6), 2, (0.0, 1.0, -2.0)))
    ticks = list(np.arange(0.0, duration, 0.02))
    log = StationLog(
        replans=2,
        plan_times=[0.01, 0.03],
        iterations=[10, 20],
        fallbacks=1,
        min_planned_separation=0.95,
        lost=[LostEvent(1, 0.8, 0.5, (0.0, 1.0, 0.0), (0.0, 0.0, 0.0))],
        setpoint_times=[ticks, ticks[:40]],
        commanded=[[(1.0, 0.0, 0.0)] * len(ticks), [(0.0, 0.0, 0.0)] * 40],
        tracking_errors=[[0.01] * (len(ticks) - 1) + [0.03], [0.5] * 40],
        beyond_tracking_margin=3,
        settling=[GoalSettling(0.05), GoalSettling(0.05)],
    )
    log.settling[0].observe(1.0, np.array([0.99, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]))
    events = EventLog(killed={1: 0.5}, goals=[(0.2, 0, (1.0, 0.0, 0.0))])
    return SimFlight(
        scenario=scenario,
        offset=OFFSET,
        truth_rows=rows,
        sim_offset=sim_offset,
        goals=scenario.goals(),
        log=log,
        hover_thrust=[0.5, 0.5],
        events=events,
        cpu=cpu_usage(0.2, 1.0, 0.0, 0.1),
        tlog_packets=[100, 50],
    )


def test_write_sim_results_summary_and_files(tmp_path: Path) -> None:
    summary = write_sim_results(two_drone_flight(), tmp_path)
    assert list(summary)[12:] == [
        "uncertified",
        "messages_lost",
        "off_path",
        "rounds_stuck",
        "area_excess",
        "speed_excess",
        "tracking_error",
        "setpoint_rate_hz",
        "setpoint_latency_s",
        "deadline_misses",
        "lost_vehicles",
        "failsafes",
        "resumed",
        "longest_stall",
        "min_planned_separation",
        "late_plan_time_s",
        "goal_changes",
        "cpu",
        "tlog_packets",
        "hover_thrust",
        "estimation_margin",
        "stalls",
        "beyond_tracking_margin",
        "margins_widened",
        "widest_margin",
        "worst_tracking",
        "steady_state_error",
        "steady_state_error_truth",
        "planner_restarts",
        "operator_commands",
        "goals",
        "sim_offset_s",
    ]
    assert summary["beyond_tracking_margin"] == 3
    # drone 0 arrived 0.01 m off (the station's estimate); the truth over the flight's last
    # 3 s (all of its 1 s): drone 0 on its way, 0.5 m away on average, drone 1 on its goal
    assert summary["steady_state_error"] == [pytest.approx(0.01), None]
    assert summary["steady_state_error_truth"] == pytest.approx([0.5, 0.0], abs=0.02)
    assert summary["operator_commands"] == [] and summary["goals"] == [[1.0, 0.0, 0.0],
                                                                        [0.0, 1.0, 0.0]]
    assert summary["sim_offset_s"] == two_drone_flight().sim_offset
    # the fleet's worst setpoint, not the lost vehicle's (0.5 m): drone 0's last one
    assert summary["worst_tracking"] == {"vehicle": 0, "t": pytest.approx(0.98),
                                         "error": pytest.approx(0.03)}
    assert summary["duration"] == pytest.approx(1.0)
    assert summary["min_separation"] == pytest.approx(1.0)
    assert summary["goal_error"] == pytest.approx([0.0, 0.0], abs=1e-9)
    # the lost vehicle's errors are not the fleet's tracking; its rate is not the fleet's
    assert summary["tracking_error"] == {"p50": pytest.approx(0.01), "max": pytest.approx(0.03)}
    assert summary["setpoint_rate_hz"] == pytest.approx(50.0)
    assert summary["lost_vehicles"] == [
        {
            "vehicle": 1,
            "t": 0.8,
            "last_telemetry_t": 0.5,
            "position": [0.0, 1.0, 0.0],
            "killed_t": 0.5,
            "detection_s": pytest.approx(0.3),
        }
    ]
    assert summary["goal_changes"] == [[0.2, 0, [1.0, 0.0, 0.0]]]
    assert summary["late_plan_time_s"] == {"p50": None, "max": None}
    assert json.loads((tmp_path / "summary.json").read_text())["tlog_packets"] == [100, 50]
    csv = np.loadtxt(tmp_path / "trajectories.csv", delimiter=",", skiprows=1)
    d0 = csv[csv[:, 1] == 0]
    np.testing.assert_allclose(d0[[0, -1], 2], [0.0, 1.0], atol=1e-9)  # the flight window only
    for name in ("trajectories.png", "separation.png", "acceleration.png"):
        assert (tmp_path / name).stat().st_size > 0, name


def test_write_sim_results_without_truth_in_the_flight(tmp_path: Path) -> None:
    flight = two_drone_flight()
    early = [r for r in flight.truth_rows if r[0] < flight.sim_offset]
    with pytest.raises(GcsError, match="no truth during the flight"):
        write_sim_results(replace(flight, truth_rows=early), tmp_path)


def test_the_summary_table_prints_when_every_vehicle_left_the_flight(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a 50-vehicle sim whose vehicles all took their failsafe: no setpoint rate, no tracking
    # error, no plan time (the table crashed on None)
    from gcs.cli.sim import _print_summary

    summary = write_sim_results(two_drone_flight(), tmp_path)
    summary.update(
        setpoint_rate_hz=None,
        tracking_error={"p50": None, "max": None},
        plan_time_s={"p50": None, "max": None},
    )
    _print_summary(summary, tmp_path)
    out = capsys.readouterr().out
    assert "setpoint rate [Hz]" in out and "-/-" in out
