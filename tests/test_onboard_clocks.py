"""The companions' clocks compared through their reports (gcs/onboard/clock_offsets.py): the
rounds are clocked by time, so a companion whose clock is off says so in the others' logs."""

from __future__ import annotations

import logging
import math
import time

import numpy as np
import pytest

from gcs.onboard.clock_offsets import BOUND, WINDOW, ClockOffsets
from gcs.onboard.messages import DroneReport, encode_report
from gcs.onboard.onboard_planner import OnboardPlanner
from planner.protocol.zenoh_transport import open_session, state_key
from planner.scenarios.scenario import load_scenario

FLEET = "clocks"


class Wall:
    def __init__(self) -> None:
        self.t = 1.8e9

    def __call__(self) -> float:
        return self.t


def warnings(caplog: pytest.LogCaptureFixture) -> list[str]:
    return [r.getMessage() for r in caplog.records
            if r.name == "gcs.onboard.clock_offsets" and r.levelno == logging.WARNING]


def test_the_least_delay_over_the_window_is_the_offset_and_beyond_the_bound_it_is_said(
    caplog: pytest.LogCaptureFixture,
) -> None:
    wall = Wall()
    offsets = ClockOffsets("drone 0", wall=wall)
    rng = np.random.default_rng(3)
    for _ in range(3 * WINDOW):  # drone 1 in step (0.2-3 ms of latency); drone 2 0.3 s ahead
        wall.t += 0.1
        offsets.observe(1, wall.t - float(rng.uniform(0.0002, 0.003)))
        offsets.observe(2, wall.t + 0.3 - float(rng.uniform(0.0002, 0.003)))
        offsets.observe(3, math.nan)  # a report never put: nothing to compare
    assert 0.0002 <= offsets.offset(1) < 0.001
    assert offsets.offset(2) == pytest.approx(-0.3, abs=0.003)
    assert set(offsets.offsets()) == {1, 2} and math.isnan(offsets.offset(3))
    said = warnings(caplog)
    assert len(said) == 1, said  # rate-limited, and only for drone 2
    assert "drone 2's reports reach drone 0 -300 ms" in said[0] and "ahead" in said[0]
    # a slow link, or a clock behind, by more than the bound
    late = ClockOffsets("drone 0", wall=wall)
    for _ in range(WINDOW):
        late.observe(4, wall.t - 2 * BOUND)
    assert "behind, or its link that slow" in warnings(caplog)[-1]


def test_a_companion_compares_the_clocks_in_the_reports_it_hears(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """On a real zenoh session: drone 1's reports put by a clock 0.25 s ahead."""
    session = open_session(None, {})
    scenario = load_scenario("config/scenarios/seed_custom.toml")
    planner = OnboardPlanner(session, FLEET, 0, scenario, scenario.planner, 0.8, 1.5, 1.0)
    try:
        report = DroneReport(1, -1, 0.0, np.zeros(3), np.zeros(3), np.ones(3), False, "hold")
        for _ in range(WINDOW):
            session.put(state_key(FLEET, 1), encode_report(report, FLEET, sent=time.time() + 0.25))
        for _ in range(500):  # bounded: 5 s
            if len(planner.offsets._seen.get(1, ())) == WINDOW:
                break
            time.sleep(0.01)
        assert -0.25 < planner.offsets.offset(1) < -0.2
        assert any("drone 1's reports reach drone 0" in m for m in warnings(caplog))
    finally:
        planner.close_blocking()
        session.close()


def test_the_station_compares_the_companions_clocks_with_its_own(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """The station's log is the one an operator reads: a companion whose clock is 0.25 s
    behind the station's (whose epoch every companion starts by) is said there, and its
    status line shows the delay."""
    import asyncio

    from gcs.onboard.supervisor import Supervisor, log_status

    session = open_session(None, {})
    supervisor = Supervisor(session, FLEET, 3)
    try:
        report = DroneReport(2, -1, 0.0, np.zeros(3), np.zeros(3), np.ones(3), False, "hold")
        for _ in range(WINDOW):
            session.put(state_key(FLEET, 2), encode_report(report, FLEET, sent=time.time() - 0.25))
        for _ in range(500):  # bounded: 5 s
            if len(supervisor.offsets._seen.get(2, ())) == WINDOW:
                break
            time.sleep(0.01)
        assert 0.25 <= supervisor.offsets.offset(2) < 0.3
        assert any("drone 2's reports reach the station +25" in m for m in warnings(caplog))
        with caplog.at_level(logging.INFO):
            log_status(supervisor)
        assert "least delay +25" in caplog.records[-1].getMessage()
    finally:
        asyncio.run(supervisor.close())
        session.close()
