"""The MAVSDK link (gcs.vehicles.link.VehicleLink) against a scripted MAVLink autopilot over UDP:
what it sends, and when. Each a fault of the ArduPilot issue at the station's own level: NaN in the
telemetry-rate commands (MAVSDK's own calls filled params 3-7 with NaN), a vehicle without GPS
yet reported as "no autopilot heartbeat", parameters for the thrust semantics, arming from LAND.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator

import pytest
from fake_mavlink_autopilot import FakeAutopilot

from gcs.ports import free_udp_ports
from gcs.vehicles.autopilots import ArduPilot
from gcs.vehicles.link import VehicleLink

pytestmark = pytest.mark.timeout(60)


@pytest.fixture
def port() -> Iterator[int]:
    yield free_udp_ports(1)


async def connected(port: int) -> VehicleLink:
    link = VehicleLink(0, f"udpin://127.0.0.1:{port}", 1, connect_timeout=10.0)
    try:
        await link.connect()
    except BaseException:
        await link.stop()
        raise
    return link


PX4_HOLD = (4 << 16) | (3 << 24)
"""PX4's custom mode AUTO.LOITER (HOLD)."""


@pytest.mark.parametrize("autopilot, mode", [(3, 0), (12, PX4_HOLD)], ids=["ardupilot", "px4"])
async def test_commands_only_after_the_heartbeat_and_never_nan(
    port: int, autopilot: int, mode: int
) -> None:
    fake = FakeAutopilot(port, autopilot=autopilot, mode=mode)
    link = await connected(port)
    try:
        assert fake.received, "no command at all"
        assert all(r.heartbeats_before > 0 for r in fake.received)
        bad = [
            (r.command, r.params) for r in fake.received if not all(map(math.isfinite, r.params))
        ]
        ours = [r.params for r in fake.received if r.command == 511 and r.params[0] == 32]
        assert ours and all(map(math.isfinite, ours[0]))  # the station's LOCAL_POSITION_NED rate
        if autopilot == 3:  # nothing at all, MAVSDK's own requests included
            assert bad == []
        # (MAVSDK's own requests to a PX4 carry NaN, MAVLink's "unset", which PX4 reads so)
        assert 32 in fake.streams  # LOCAL_POSITION_NED asked for
    finally:
        await link.stop()
        fake.close()


async def test_before_gps_the_link_waits_and_says_so(
    port: int, caplog: pytest.LogCaptureFixture
) -> None:
    fake = FakeAutopilot(port, autopilot=3, gps_at=1.5)
    link = VehicleLink(0, f"udpin://127.0.0.1:{port}", 1, connect_timeout=10.0)
    try:
        with caplog.at_level(logging.INFO):
            await link.connect()
        assert isinstance(link.autopilot, ArduPilot)
        assert (
            "vehicle 0 (ArduPilot): heartbeat seen, no position estimate yet (waiting for GPS)"
            in caplog.text
        )
        assert "no autopilot heartbeat" not in caplog.text
    finally:
        await link.stop()  # a MAVSDK instance left to the collector crashes the interpreter
        fake.close()


async def test_thrust_parameters_set_through_mavsdk_and_arming_from_land(port: int) -> None:
    fake = FakeAutopilot(port, autopilot=3, mode=9)  # LAND, disarmed
    link = await connected(port)
    try:
        assert fake.params["GUID_OPTIONS"] == 8.0 and fake.params["ATC_ANGLE_BOOST"] == 0.0
        assert fake.params["GUID_TIMEOUT"] == 1.0
        await link.arm()
        assert fake.armed and fake.mode == 4  # GUIDED, never BRAKE
        modes = [r.params[1] for r in fake.received if r.command == 176]
        assert 17.0 not in modes
    finally:
        await link.stop()
        fake.close()


@pytest.mark.parametrize("correct", [True, False], ids=["gps_correction", "off"])
@pytest.mark.parametrize("autopilot, mode", [(3, 0), (12, PX4_HOLD)], ids=["ardupilot", "px4"])
async def test_the_raw_gps_is_asked_for_only_where_the_station_corrects_to_it(
    port: int, correct: bool, autopilot: int, mode: int
) -> None:
    """PX4 streams GPS_RAW_INT at its own (low) rate and ArduPilot not at all unless asked;
    `station.gps_correction` needs it at `gcs.vehicles.link.GPS_RATE`, and nothing else does."""
    from gcs.estimation.gps_correction import GpsCorrection
    from gcs.vehicles.link import GPS_RATE

    fake = FakeAutopilot(port, autopilot=autopilot, mode=mode)
    link = VehicleLink(
        0, f"udpin://127.0.0.1:{port}", 1, connect_timeout=10.0,
        gps_correction=GpsCorrection() if correct else None,
    )  # fmt: skip
    try:
        await link.connect()
        if correct:
            assert fake.streams.get(24) == pytest.approx(1e6 / GPS_RATE)
        else:
            assert 24 not in fake.streams
    finally:
        await link.stop()
        fake.close()
