"""The per-autopilot adapters (gcs.vehicles.autopilots) against a fake ArduCopter: each fault of the
ArduPilot issue, plus the adapter choice from the HEARTBEAT and the fleet file's `gps`."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import pytest
from autopilot_fakes import GPS_FLAGS, NO_GPS_FLAGS, FakeArduCopter

from gcs.config.fleet import load_fleet_config
from gcs.exceptions import FleetConfigError, VehicleCommandError
from gcs.streaming.setpoints import HoverThrustEstimator
from gcs.vehicles.autopilots import (
    PX4,
    ArduPilot,
    Autopilot,
    AutopilotParameterError,
    VehicleNotReadyError,
    autopilot_for,
    finite_params,
    kind_of_heartbeat,
    wait_ready,
)
from gcs.vehicles.autopilots.ardupilot_modes import CopterMode
from gcs.vehicles.autopilots.base import GLOBAL_POSITION_INT, LOCAL_POSITION_NED
from gcs.vehicles.session import Telemetry

BRAKE, GUIDED, LAND = int(CopterMode.BRAKE), int(CopterMode.GUIDED), int(CopterMode.LAND)


# --- which adapter ---------------------------------------------------------------------------


def test_the_heartbeat_autopilot_field_picks_the_adapter() -> None:
    assert kind_of_heartbeat(3) == "ARDUPILOT" and kind_of_heartbeat(12) == "PX4"
    assert kind_of_heartbeat(8) is None  # MAV_AUTOPILOT_INVALID: a gimbal, a camera, a GCS
    assert type(autopilot_for("ARDUPILOT")) is ArduPilot
    assert type(autopilot_for("PX4")) is PX4
    assert type(autopilot_for("GENERIC")) is Autopilot
    assert autopilot_for("ARDUPILOT", gps=False).gps is False


def test_ardupilot_modes_in_the_station_vocabulary() -> None:
    adapter, tel = ArduPilot(), Telemetry()
    names = {4: "OFFBOARD", 20: "OFFBOARD", 17: "HOLD", 9: "LAND", 0: "STABILIZE"}
    for mode, name in [*names.items(), (99, "custom mode 99")]:
        adapter.observe("HEARTBEAT", {"custom_mode": mode}, tel)
        assert tel.flight_mode == name


# --- fault: a NaN command crashes the autopilot ----------------------------------------------


def test_no_command_parameter_is_ever_nan() -> None:
    assert finite_params("x", (511, 20000.0)) == (511.0, 20000.0, 0, 0, 0, 0, 0)
    with pytest.raises(ValueError, match="7 finite parameters"):
        finite_params("set message interval", (32, 20000.0, math.nan))
    with pytest.raises(ValueError):
        finite_params("x", (0,) * 8)


async def test_every_ardupilot_command_spells_out_its_seven_parameters() -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, CopterMode.LAND)
    await adapter.configure(fake)
    await adapter.arm(fake)
    await adapter.takeoff(fake, 2.0, timeout=2.0)
    await adapter.start_offboard(fake)
    await adapter.hold(fake, streaming=True)
    await adapter.land(fake)
    assert fake.commands and all(len(p) == 7 for _, p in fake.commands)
    assert fake.mavsdk_actions == []  # MAVSDK's own commands would carry NaN before it knows


def test_ardupilot_asks_for_every_stream_it_reads() -> None:
    """ArduPilot sends a new client nothing but its HEARTBEAT: the landed state and the EKF
    status are asked for too."""
    wanted = dict(ArduPilot().telemetry_intervals(True, False, 50.0))
    assert wanted[LOCAL_POSITION_NED] == 50.0 and wanted[GLOBAL_POSITION_INT] == 50.0
    assert 245 in wanted and 193 in wanted  # EXTENDED_SYS_STATE, EKF_STATUS_REPORT
    assert dict(PX4().telemetry_intervals(False, False, 50.0)) == {LOCAL_POSITION_NED: 50.0}


# --- fault: thrust means something else ------------------------------------------------------


async def test_guid_options_bit_3_and_no_angle_boost_are_set_and_read_back() -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter)
    fake.params["GUID_OPTIONS"] = 1.0  # another option the user set: kept
    await adapter.configure(fake)
    assert fake.params["GUID_OPTIONS"] == 9.0
    assert fake.params["ATC_ANGLE_BOOST"] == 0.0
    assert fake.params["GUID_TIMEOUT"] == 1.0  # a stale target flown 1 s, not 3
    assert adapter.thrust(0.38) == 0.38  # throttle now: the station's thrust unchanged


@pytest.mark.parametrize("frozen", ["GUID_OPTIONS", "ATC_ANGLE_BOOST", "GUID_TIMEOUT"])
async def test_a_parameter_that_does_not_stick_is_refused_by_name(frozen: str) -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, frozen=[frozen])
    with pytest.raises(AutopilotParameterError) as caught:
        await adapter.configure(fake)
    assert caught.value.name == frozen
    assert str(caught.value).startswith(f"vehicle 0: set {frozen} failed: {frozen} must have")
    assert "reads back" in str(caught.value)


async def test_a_parameter_that_cannot_be_read_is_refused_by_name() -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter)
    del fake.params["ATC_ANGLE_BOOST"]
    with pytest.raises(AutopilotParameterError, match="ATC_ANGLE_BOOST .*could not be read"):
        await adapter.configure(fake)


async def test_a_hover_thrust_far_from_mot_thst_hover_is_warned(
    caplog: pytest.LogCaptureFixture,
) -> None:
    """... and the vehicle's own is what the setpoints start from (Telemetry.hover_thrust),
    read again after its takeoff, in which it learns it; MOT_THST_EXPO is read and logged."""
    adapter = ArduPilot(hover_thrust=0.56)
    fake = FakeArduCopter(adapter)
    with caplog.at_level(logging.INFO):
        await adapter.configure(fake)
    assert "hover_thrust 0.56 in the fleet file, MOT_THST_HOVER 0.38" in caplog.text
    assert "MOT_THST_EXPO 0.65" in caplog.text
    assert fake.telemetry.hover_thrust == pytest.approx(0.38)
    fake.params["MOT_THST_HOVER"] = 2.0  # no hover thrust: the one before stays
    assert await adapter.read_hover_thrust(fake) is None
    assert fake.telemetry.hover_thrust == pytest.approx(0.38)


def test_the_setpoints_start_from_the_vehicle_s_own_hover_thrust() -> None:
    """`HoverThrustEstimator.adopt`: the vehicle's value, once per value it reports (an online
    estimate refined since is kept until the vehicle reports a new one)."""
    hover = HoverThrustEstimator(0.56)
    hover.adopt(0.38)
    assert hover.value == pytest.approx(0.38)
    hover.value = 0.40  # refined online
    hover.adopt(0.38)
    assert hover.value == pytest.approx(0.40)
    hover.adopt(0.39)
    assert hover.value == pytest.approx(0.39)


# --- fault: arming from LAND fails for good --------------------------------------------------


@pytest.mark.parametrize("mode", [CopterMode.LAND, CopterMode.BRAKE, CopterMode.STABILIZE])
async def test_arming_from_any_landed_mode_goes_through_guided(mode: CopterMode) -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, mode)
    await adapter.arm(fake)
    assert fake.armed and fake.mode == GUIDED
    assert "BRAKE" not in fake.modes


async def test_hold_is_brake_and_arming_after_it_works() -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, CopterMode.GUIDED, armed=True)
    await adapter.hold(fake, streaming=True)
    assert fake.mode == BRAKE and fake.released == ["hold"]  # MAVSDK's re-sending ended first
    fake.armed = False  # landed and disarmed meanwhile
    await adapter.arm(fake)
    assert fake.armed and fake.modes == ["BRAKE", "GUIDED"]


async def test_a_mode_change_not_seen_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("gcs.vehicles.autopilots.ardupilot.MODE_TIMEOUT", 0.2)
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, CopterMode.BRAKE)

    async def stay_in_brake(name: str, command: int, params: tuple[float, ...]) -> None:
        if command == 176:
            return  # acknowledged, but the mode does not change
        await FakeArduCopter.command(fake, name, command, params)

    fake.command = stay_in_brake  # type: ignore[method-assign]
    with pytest.raises(VehicleCommandError, match="mode GUIDED failed: not seen within 0.2 s "
                       r"\(mode BRAKE, armed False\)"):  # fmt: skip
        await adapter.arm(fake)


async def test_a_hold_during_takeoff_stops_the_climb_before_brake(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """BRAKE keeps a takeoff's vertical target: a zero velocity target comes first."""
    import asyncio

    monkeypatch.setattr("gcs.vehicles.autopilots.ardupilot.STOP_TIME", 0.01)
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, climbs=False)
    await adapter.arm(fake)
    takeoff = asyncio.create_task(adapter.takeoff(fake, 2.0, timeout=5.0))
    await asyncio.sleep(0.05)
    takeoff.cancel()  # the station cancels the takeoff, then holds
    await asyncio.gather(takeoff, return_exceptions=True)
    await adapter.hold(fake, streaming=False)
    [(message, fields)] = fake.messages
    assert message == "SET_POSITION_TARGET_LOCAL_NED" and fields["vz"] == 0.0
    assert fake.mode == BRAKE
    fake.messages.clear()
    await adapter.hold(fake, streaming=True)  # not taking off: BRAKE at once
    assert fake.messages == []


def test_a_stall_release_in_guided_brakes_at_once() -> None:
    """ArduPilot has no offboard-loss failsafe (in GUIDED it levels after GUID_TIMEOUT and
    drifts): the watchdog's release sends BRAKE itself, synchronously, all 7 params given."""
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, CopterMode.GUIDED, armed=True)
    fake.release("station stalled for 0.60 s")
    [(message, fields)] = fake.sent_now
    assert message == "COMMAND_LONG" and fields["param2"] == float(BRAKE)
    assert all(f"param{k}" in fields for k in range(1, 8))
    assert fake.mode == BRAKE and fake.telemetry.flight_mode == "HOLD"  # the health check's cue


@pytest.mark.parametrize("mode", [CopterMode.LAND, CopterMode.RTL])
def test_a_release_after_its_own_failsafe_is_not_fought(mode: CopterMode) -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, mode, armed=True)
    fake.release("vehicle left offboard")
    assert fake.sent_now == [] and fake.mode == int(mode)


async def test_the_station_hold_is_not_taken_for_a_stall() -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, CopterMode.GUIDED, armed=True)
    await adapter.land(fake)
    assert fake.sent_now == [] and fake.modes == ["LAND"]


async def test_takeoff_in_guided_to_the_height_above_its_start() -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, CopterMode.LAND)
    await adapter.arm(fake)
    await adapter.takeoff(fake, 2.0, timeout=2.0)
    command, params = fake.commands[-1]
    assert command == 22 and params[6] == 2.0


async def test_a_takeoff_that_does_not_climb_says_what_it_saw() -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter, climbs=False)
    await adapter.arm(fake)
    with pytest.raises(VehicleCommandError, match="not 2.00 m above its start after 0.3 s: saw "
                       "mode GUIDED, landed state ON_GROUND, 0.00 m up"):  # fmt: skip
        await adapter.takeoff(fake, 2.0, timeout=0.3)


# --- fault: before GPS lock, "no heartbeat" --------------------------------------------------


async def test_before_gps_the_wait_says_what_is_missing(caplog: pytest.LogCaptureFixture) -> None:
    adapter = ArduPilot()
    fake = FakeArduCopter(adapter)
    fake.ekf(NO_GPS_FLAGS)
    with caplog.at_level(logging.INFO), pytest.raises(VehicleNotReadyError) as caught:
        await wait_ready(0, adapter, fake.telemetry, True, 0.2, fake.clock)
    expected = "vehicle 0 (ArduPilot): heartbeat seen, no position estimate yet (waiting for GPS)"
    assert str(caught.value).startswith(expected + " after 0.2 s")
    assert "station.ready_timeout" in str(caught.value)
    assert expected in caplog.text
    assert "no autopilot heartbeat" not in str(caught.value)


async def test_the_wait_ends_when_gps_is_in_use() -> None:
    import asyncio

    adapter = ArduPilot()
    fake = FakeArduCopter(adapter)
    fake.ekf(NO_GPS_FLAGS)
    loop = asyncio.get_running_loop()
    loop.call_later(0.1, fake.ekf, GPS_FLAGS)
    await wait_ready(0, adapter, fake.telemetry, True, 5.0, fake.clock)
    assert adapter.missing(fake.telemetry, True) is None


def test_what_is_missing_in_order() -> None:
    adapter, tel = ArduPilot(), Telemetry()
    assert adapter.missing(tel, False) == "no flight mode yet"
    adapter.observe("HEARTBEAT", {"custom_mode": 0}, tel)
    assert adapter.missing(tel, False) == "no position estimate yet (no EKF_STATUS_REPORT)"
    adapter.observe("EKF_STATUS_REPORT", {"flags": GPS_FLAGS}, tel)
    assert adapter.missing(tel, False) == "no landed state yet (no EXTENDED_SYS_STATE)"
    tel.landed_state = "IN_AIR"
    tel.samples = 1
    assert adapter.missing(tel, True) == "no global position yet (no GLOBAL_POSITION_INT)"
    assert adapter.missing(tel, False) is None


# --- GUIDED_NOGPS where the fleet file says so -----------------------------------------------


async def test_a_vehicle_without_gps_flies_guided_nogps() -> None:
    adapter = ArduPilot(gps=False)
    fake = FakeArduCopter(adapter, CopterMode.LAND)
    fake.ekf(NO_GPS_FLAGS)
    assert "motion capture" in (adapter.missing(fake.telemetry, False) or "")
    fake.ekf(int(NO_GPS_FLAGS & ~128 | 8))  # a relative position (external navigation)
    assert adapter.missing(fake.telemetry, False) is None
    await adapter.arm(fake)
    assert fake.mode == int(CopterMode.GUIDED_NOGPS) and fake.armed
    await adapter.start_offboard(fake)
    assert fake.mode == int(CopterMode.GUIDED_NOGPS)
    with pytest.raises(VehicleCommandError, match="gps = false"):
        await adapter.takeoff(fake, 2.0, timeout=1.0)
    await adapter.hold(fake, streaming=True)
    assert fake.mode == LAND  # no position hold without a position


FLEET = """
[station]
zenoh = false
ready_timeout = 60.0
[[vehicles]]
url = "udpin://0.0.0.0:14640"
system_id = 1
gps = {gps}
goal = [0.0, 0.0, 2.0]
"""


def test_fleet_file_gps_and_ready_timeout(tmp_path: Path) -> None:
    path = tmp_path / "fleet.toml"
    path.write_text(FLEET.format(gps="false"))
    config = load_fleet_config(path)
    assert config.vehicles[0].gps is False and config.station.ready_timeout == 60.0
    path.write_text(FLEET.format(gps='"no"'))
    with pytest.raises(FleetConfigError, match=r"vehicles\[0\]\.gps"):
        load_fleet_config(path)
    path.write_text("origin = [47.4, 8.5, 488.0]\n" + FLEET.format(gps="false"))
    with pytest.raises(FleetConfigError, match="no global position"):
        load_fleet_config(path)


def test_the_shipped_arducopter_fleet_file_loads() -> None:
    root = Path(__file__).resolve().parents[1]
    config = load_fleet_config(root / "config" / "arducopter_sitl_swap.toml")
    assert [v.system_id for v in config.vehicles] == [1, 2]
    assert config.origin is not None and config.station.ready_timeout == 90.0


async def test_offboard_start_is_asked_again_while_mavsdk_holds_no_setpoint(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """MAVSDK's NO_SETPOINT_SET (seen once with five companions on two cores, 4 s into the
    stream): asked again, a bounded number of times; any other refusal at once."""
    import gcs.vehicles.autopilots.base as base

    monkeypatch.setattr(base, "OFFBOARD_RETRY", 0.0)

    class Channel:
        index = 3

        def __init__(self, refusals: list[str]) -> None:
            self.refusals = refusals
            self.asked = 0

        async def mavsdk(self, action: str) -> None:
            assert action == "offboard start"
            self.asked += 1
            if self.refusals:
                raise VehicleCommandError(3, action, self.refusals.pop(0))

    late = Channel(["NO_SETPOINT_SET; origin: start(); params: ()"] * 2)
    await PX4().start_offboard(late)  # type: ignore[arg-type]
    assert late.asked == 3
    never = Channel(["NO_SETPOINT_SET"] * 10)
    with pytest.raises(VehicleCommandError, match="NO_SETPOINT_SET"):
        await PX4().start_offboard(never)  # type: ignore[arg-type]
    assert never.asked == base.OFFBOARD_TRIES
    other = Channel(["COMMAND_DENIED"])
    with pytest.raises(VehicleCommandError, match="COMMAND_DENIED"):
        await PX4().start_offboard(other)  # type: ignore[arg-type]
    assert other.asked == 1
