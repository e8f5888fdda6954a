"""The setpoint streamer's parts: the telemetry board shared between processes, the plan book
the station mirrors to the streamer, the messages between them, the stale-telemetry guard."""

from __future__ import annotations

import multiprocessing as mp
import pickle

import numpy as np
import pytest
from station_fakes import ScriptedPlanner, fake_station, line_scenario, straight_plan, wait_until
from virtual_time import VirtualClock, run_virtual

from gcs.estimation.frames import ned_to_fleet
from gcs.streaming.board import TelemetryBoard
from gcs.streaming.messages import Book, Call, Records, Result, picklable_error
from gcs.streaming.plan_book import Cleared, PlanBook
from gcs.streaming.streamer import STALE_RELEASE
from gcs.vehicles.autopilots.errors import AutopilotParameterError
from gcs.vehicles.session import Telemetry
from planner.protocol.plan import ReplanRequest


def _write(name: str, size: int) -> None:
    board = TelemetryBoard(size, name=name)
    tel = Telemetry(position_ned=np.array([1.0, 2.0, -3.0]), velocity_ned=np.array([0.1, 0.0, 0.0]),
                    position_time=12.5, flight_mode="OFFBOARD", armed=True, last_update=12.5,
                    samples=7, landed_state="IN_AIR")
    board.publish(size - 1, tel, np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.0, 0.0]), "offboard")
    board.gap(size - 1, "telemetry", 1.25, 12.5)
    board.tick(13.0, 0.8)
    board.close()


def test_a_board_written_in_another_process_is_read_here() -> None:
    board = TelemetryBoard(3, shared=True)
    try:
        assert board.telemetry(2).flight_mode == "UNKNOWN" and board.telemetry(2).samples == 0
        child = mp.get_context("spawn").Process(target=_write, args=(board.name, 3))
        child.start()
        child.join(30)
        assert child.exitcode == 0
        tel = board.telemetry(2)
        assert tel.flight_mode == "OFFBOARD" and tel.armed and tel.samples == 7
        assert np.allclose(tel.position_ned, [1.0, 2.0, -3.0]) and tel.landed_state == "IN_AIR"
        p, v = board.fleet_state(2)
        assert np.allclose(p, [1.0, 2.0, 3.0]) and np.allclose(v, [0.1, 0.0, 0.0])
        assert board.link_state(2) == "offboard"
        gaps = board.gaps(2)
        assert gaps["telemetry_gap"] == 1.25 and gaps["loop_gap"] == 0.8 and gaps["tick"] == 13.0
        assert np.all(np.isnan(board.fleet_state(0)[0]))  # never written
        name = board.name
    finally:
        board.close()
    assert name is not None
    with pytest.raises(FileNotFoundError):
        TelemetryBoard(3, name=name)  # the board that made it removed it


def test_the_streamers_book_follows_the_stations() -> None:
    scenario = line_scenario(2)
    request = ReplanRequest(0, 2.0, scenario.starts(), np.zeros((2, 3)), scenario.goals(),
                            ~np.eye(2, dtype=bool))
    plan = straight_plan(request, 0, scenario.planner)
    streamer = PlanBook(2)
    station = PlanBook(2, lambda change: streamer.apply(pickle.loads(pickle.dumps(change)), 1.0))
    station.hold(1, np.array([0.0, 1.0, 1.0]))
    station.stage(0, plan, now=1.0)  # takes over at its t0, 2.0
    for book in (station, streamer):
        assert book.plan_at(0, 1.5) is None and book.flown(0) is not None
        assert book.plan_at(0, 2.0) is not None and book.plan_at(0, 2.0).round_id == 0
        assert np.allclose(book.holds[1], [0.0, 1.0, 1.0])
    station.clear(0)
    assert streamer.plans[0] is None and streamer.pending[0] is None


def test_what_crosses_the_socket_pickles() -> None:
    error = AutopilotParameterError(3, "FS_GCS_ENABLE", "the value 7", 0.0, "to brake")
    again = pickle.loads(pickle.dumps(Result(1, error=picklable_error(error)))).error
    assert type(again) is AutopilotParameterError and str(again) == str(error)
    assert again.name == "FS_GCS_ENABLE" and again.vehicle == 3  # the fields, as raised
    for message in (Call(1, 0, "takeoff", (2.0,)), Book(Cleared(1)),
                    Records(((0.0, 1.0, 2.0, 3.0, 0.01),), 0, (0.5,), 0.0)):
        assert pickle.loads(pickle.dumps(message)) == message


def test_late_telemetry_is_carried_along_the_plan_and_none_is_flown_blind() -> None:
    """A vehicle whose telemetry stops (its link out one way) gets setpoints computed from
    its last state carried along its plan to now (not the raw stale state: its feedback would
    push it on by speed x age), until the state is STALE_RELEASE old; then its stream is
    released (MAVSDK would re-send the last attitude for ever): no attitude is flown blind."""
    scenario = line_scenario(2)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            fakes[1].silent = True  # its telemetry stops; it still hears us
            sent = fakes[1].setpoints
            errors_before = len(gcs.log.tracking_errors[1])
            await wait_until(gcs, 1.0 + STALE_RELEASE - 0.05)
            assert fakes[1].setpoints - sent >= (STALE_RELEASE - 0.1) / 0.02  # all of them
            # the state carried along the plan: the feedback sees no error growing with the
            # age (from the stale state it reaches 0.13 m here, carried along the plan 0.08)
            before = max(gcs.log.tracking_errors[1][errors_before - 5 : errors_before])
            late_errors = gcs.log.tracking_errors[1][errors_before:]
            assert late_errors and max(late_errors) < before + 0.05, (before, late_errors)
            # the fake flies the commands exactly: carried along the plan, it stays on it
            plan = gcs.fleet.plan_at(1, gcs.time())
            assert plan is not None
            where = ned_to_fleet(fakes[1].position)
            assert np.linalg.norm(where - plan.sample(gcs.time())[0]) < 0.03
            late = fakes[1].setpoints
            await wait_until(gcs, 1.0 + STALE_RELEASE + 0.1)
            assert fakes[1].setpoints - late <= 4
            assert fakes[1].released and fakes[1].released[0].startswith("no telemetry for")
            await gcs.finish()

    run_virtual(main)
