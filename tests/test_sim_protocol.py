"""The vehicle's MAVLink endpoint: command results, streams, and bad input that must not hurt."""

from __future__ import annotations

import asyncio
import logging
import math
import time

import pytest
from conftest_sim import RawClient, free_base_port, wait_for

from sim.autopilot.modes import MAIN_AUTO, MAIN_MANUAL, MAIN_OFFBOARD, SUB_AUTO_LAND
from sim.fleet import SimFleet, Spawn

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED = 0, 1, 2, 3


@pytest.fixture
async def fleet_and_client():
    """Vehicle 0 hovering at 2 m, vehicle 1 landed; a client listening on vehicle 0's port."""
    port = free_base_port(2)
    fleet = SimFleet(
        [Spawn((0.0, 0.0, -2.0)), Spawn((5.0, 0.0, 0.0), airborne=False)], base_port=port
    )
    client = await RawClient.open(("127.0.0.1", port))
    client1 = await RawClient.open(("127.0.0.1", port + 1))
    await fleet.start()
    await client.wait_message("HEARTBEAT", 3.0, since=0.0)
    await client1.wait_message("HEARTBEAT", 3.0, since=0.0)
    try:
        yield fleet, client, client1
    finally:
        await fleet.stop()
        client.close()
        client1.close()


async def test_command_results(fleet_and_client) -> None:
    fleet, c0, c1 = fleet_and_client
    M = c0.mavlink
    assert await c0.command(1, 31999) == UNSUPPORTED  # unknown command
    # Offboard without a setpoint stream.
    assert await c0.command(1, M.MAV_CMD_DO_SET_MODE, 1, MAIN_OFFBOARD) == TEMP_REJECTED
    assert fleet.truth(0).mode == "HOLD"
    # A PX4 mode the simulator does not fly.
    assert await c0.command(1, M.MAV_CMD_DO_SET_MODE, 1, MAIN_MANUAL) == UNSUPPORTED
    # Not a custom mode.
    assert await c0.command(1, M.MAV_CMD_DO_SET_MODE, 0, MAIN_AUTO) == UNSUPPORTED
    # Disarm in flight without force.
    assert await c0.command(1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0) == DENIED
    assert fleet.truth(0).armed
    # Streams: unknown id, then a real change measured at the client.
    assert await c0.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000) == UNSUPPORTED
    assert await c0.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, 100000) == ACCEPTED  # ATTITUDE
    await asyncio.sleep(0.1)
    t = time.monotonic()
    await asyncio.sleep(1.0)
    n = len(c0.of_type("ATTITUDE", t))
    assert 8 <= n <= 12, n
    assert await c0.command(1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 30, -1) == ACCEPTED
    await asyncio.sleep(0.1)
    t = time.monotonic()
    await asyncio.sleep(0.3)
    assert not c0.of_type("ATTITUDE", t)
    # REQUEST_MESSAGE: AUTOPILOT_VERSION arrives after the ACK.
    t = time.monotonic()
    assert await c0.command(1, M.MAV_CMD_REQUEST_MESSAGE, 148) == ACCEPTED
    version = await c0.wait_message("AUTOPILOT_VERSION", 1.0, since=t)
    assert version.capabilities & M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert await c0.command(1, M.MAV_CMD_REQUEST_MESSAGE, 245) == ACCEPTED  # EXTENDED_SYS_STATE
    assert await c0.command(1, M.MAV_CMD_REQUEST_MESSAGE, 4242) == UNSUPPORTED

    # The landed, disarmed vehicle 1.
    assert await c1.command(2, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 7)) == TEMP_REJECTED
    assert await c1.command(2, M.MAV_CMD_NAV_LAND) == DENIED
    assert await c1.command(2, M.MAV_CMD_DO_SET_MODE, 1, MAIN_AUTO, 2) == TEMP_REJECTED  # takeoff
    state = await c1.wait_message("EXTENDED_SYS_STATE", 1.0)
    assert state.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    # Arm, take off to 3 m above home (AMSL altitude in param7), then land.
    assert await c1.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    home = fleet.vehicles[1].params.home_alt_m
    assert await c1.command(2, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), home + 500) == DENIED
    assert await c1.command(2, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), home + 3.0) == ACCEPTED
    assert fleet.truth(1).mode == "TAKEOFF"
    await wait_for(lambda: fleet.truth(1).mode == "HOLD", 6.0, what="takeoff done")
    assert abs(fleet.truth(1).position_ned[2] + 3.0) < 0.2
    assert await c1.command(2, M.MAV_CMD_NAV_LAND) == ACCEPTED
    t = time.monotonic()
    beat = await c1.wait_message("HEARTBEAT", 1.5, since=t)
    assert (beat.custom_mode >> 16 & 0xFF, beat.custom_mode >> 24) == (MAIN_AUTO, SUB_AUTO_LAND)
    await wait_for(lambda: not fleet.truth(1).armed, 8.0, what="landed and disarmed")
    assert fleet.truth(1).landed and fleet.truth(1).position_ned[2] == 0.0
    # Vehicle 0 never moved through all of this.
    assert abs(fleet.truth(0).position_ned[2] + 2.0) < 0.01


async def test_commands_for_another_system_are_ignored(fleet_and_client) -> None:
    fleet, c0, _ = fleet_and_client
    M = c0.mavlink
    t = time.monotonic()
    c0.send(c0.mav.command_long_encode(7, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                       0, 0, 0, 0, 0))
    c0.send(c0.mav.command_long_encode(1, 100, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196,
                                       0, 0, 0, 0, 0))  # for a camera component
    await asyncio.sleep(0.3)
    assert not c0.of_type("COMMAND_ACK", t)
    assert fleet.truth(0).armed


async def test_bad_input_is_dropped_and_logged(fleet_and_client, caplog) -> None:
    fleet, c0, c1 = fleet_and_client
    M = c0.mavlink
    caplog.set_level(logging.WARNING, logger="sim")
    vehicle = fleet.vehicles[0]
    addr = fleet.address(0)
    before = fleet.truth(0)
    good = c0.mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(c0.mav)

    def att(q, thrust, mask=0b111):
        return c0.mav.set_attitude_target_encode(0, 1, 1, mask, q, 0.0, 0.0, 0.0, thrust)

    bad = [
        b"\x00\x01\x02garbage\xff" * 20,
        bytes(range(256)),
        good[: len(good) // 2],  # truncated frame
        good[:-1] + bytes([good[-1] ^ 0xFF]),  # bad CRC
        b"\xfd\xff" + b"\x00" * 5,  # a v2 header claiming 255 bytes of payload
        b"",
    ]
    for data in bad:
        c0.send_raw(data, addr)
    bad_messages = [
        att([math.nan, 0, 0, 0], 0.5),
        att([2.0, 0, 0, 0], 0.5),  # non-unit
        att([0.0, 0, 0, 0], 0.5),
        att([1.0, 0, 0, 0], 1.5),  # thrust out of range
        att([1.0, 0, 0, 0], -0.1),
        att([1.0, 0, 0, 0], math.nan),
        att([1.0, 0, 0, 0], 0.5, mask=0b111 | 128),  # ignores attitude and rates
        c0.mav.set_attitude_target_encode(0, 1, 1, 0, [1, 0, 0, 0], math.inf, 0, 0, 0.5),
        c0.mav.set_position_target_local_ned_encode(
            0, 1, 1, 1, 0, math.nan, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        c0.mav.set_position_target_local_ned_encode(
            0, 1, 1, 99, 0, 0, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0
        ),
        c0.mav.param_set_encode(1, 1, b"MPC_THR_HOVER", math.nan, M.MAV_PARAM_TYPE_REAL32),
        c0.mav.param_set_encode(1, 1, b"MAV_SYS_ID", 9.0, M.MAV_PARAM_TYPE_REAL32),
        c0.mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32),
        c0.mav.command_long_encode(1, 1, M.MAV_CMD_DO_SET_MODE, 0, math.nan, 6, 0, 0, 0, 0, 0),
        c0.mav.command_long_encode(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.5, 0, 0, 0, 0, 0, 0),
    ]
    other_sysid = c0.mav.set_attitude_target_encode(0, 9, 1, 0b111, [0.0, 1.0, 0.0, 0.0], 0, 0,
                                                    0, 0.9)
    for msg in bad_messages:
        c0.send(msg, addr)
    c0.send(other_sysid, addr)
    # A valid frame after the truncated one still gets through, in its own datagram.
    t = time.monotonic()
    c0.send_raw(good, addr)
    ack = await c0.wait_message("COMMAND_ACK", 1.0, since=t, match=lambda m: m.command == 31999)
    assert ack.result == UNSUPPORTED
    await asyncio.sleep(0.3)

    # Nothing changed: no setpoint taken, same mode, still armed, hovering in place.
    assert vehicle.setpoint is None
    after = fleet.truth(0)
    assert after.mode == before.mode == "HOLD" and after.armed
    assert math.dist(after.position_ned, before.position_ned) < 0.01
    assert math.isclose(vehicle.params.hover_thrust, 0.5)
    assert fleet.state == "running" and not fleet._task.done()
    # Offboard still refused: none of those setpoints counted as a stream.
    assert await c0.command(1, M.MAV_CMD_DO_SET_MODE, 1, MAIN_OFFBOARD) == TEMP_REJECTED
    # Each bad thing was logged.
    text = caplog.text
    assert "truncated frame" in text
    assert "bad data" in text
    assert "not a finite unit quaternion" in text
    assert "thrust" in text and "outside [0, 1]" in text
    assert "coordinate_frame 99" in text
    assert "read-only" in text and "unknown parameter 'NO_SUCH_PARAM'" in text
    assert "non-finite mode" in text
    assert "neither 0 nor 1" in text
    assert vehicle.rejected_messages >= 10
    assert vehicle.link.rx_errors >= 4
    # The other vehicle never heard any of it.
    assert fleet.vehicles[1].setpoint is None and fleet.truth(1).mode == "HOLD"


async def test_kill_silences_and_freezes(fleet_and_client) -> None:
    fleet, c0, _ = fleet_and_client
    fleet.kill(0)
    frozen = fleet.truth(0)
    await asyncio.sleep(0.1)
    t = time.monotonic()
    await asyncio.sleep(0.5)
    assert not c0.messages or all(tm < t for tm, _ in c0.messages)
    assert fleet.truth(0).position_ned == frozen.position_ned and not fleet.truth(0).alive
    c0.send(c0.mav.command_long_encode(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0), fleet.address(0))
    await asyncio.sleep(0.3)
    assert not c0.of_type("COMMAND_ACK", t)


async def test_offboard_position_velocity_and_rates(fleet_and_client) -> None:
    """SET_POSITION_TARGET_LOCAL_NED (position, velocity) and body-rate SET_ATTITUDE_TARGET."""
    fleet, c0, _ = fleet_and_client
    M = c0.mavlink
    addr = fleet.address(0)
    setpoint = {"kind": "position"}

    async def stream() -> None:
        for _ in range(300):  # bounded: 15 s
            if setpoint["kind"] == "position":
                c0.send(c0.mav.set_position_target_local_ned_encode(
                    0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1001_1111_1000,
                    3.0, 1.0, -2.5, 0, 0, 0, 0, 0, 0, 0.5, 0), addr)
            elif setpoint["kind"] == "velocity":
                c0.send(c0.mav.set_position_target_local_ned_encode(
                    0, 1, 1, M.MAV_FRAME_LOCAL_NED, 0b0000_1101_1100_0111,
                    0, 0, 0, 0.0, -1.0, 0.0, 0, 0, 0, 0, 0), addr)
            else:  # yaw rate 0.5 rad/s, level, hover thrust
                c0.send(c0.mav.set_attitude_target_encode(
                    0, 1, 1, 0b1000_0011, [1, 0, 0, 0], 0, 0, 0.5, 0.5), addr)
            await asyncio.sleep(0.05)

    task = asyncio.create_task(stream())
    try:
        await asyncio.sleep(0.2)
        assert await c0.command(1, M.MAV_CMD_DO_SET_MODE, 1, MAIN_OFFBOARD) == ACCEPTED
        await wait_for(
            lambda: math.dist(fleet.truth(0).position_ned, (3.0, 1.0, -2.5)) < 0.1
            and abs(fleet.truth(0).yaw - 0.5) < 0.05,
            10.0,
            what="position setpoint reached",
        )
        setpoint["kind"] = "velocity"
        await asyncio.sleep(2.0)
        v = fleet.truth(0).velocity_ned
        assert math.dist(v, (0.0, -1.0, 0.0)) < 0.1
        setpoint["kind"] = "rates"
        await asyncio.sleep(0.3)
        yaw0, t0 = fleet.truth(0).yaw, fleet.truth(0).t
        await asyncio.sleep(1.0)
        yaw1, t1 = fleet.truth(0).yaw, fleet.truth(0).t
        assert (yaw1 - yaw0) / (t1 - t0) == pytest.approx(0.5, rel=0.1)
        assert fleet.truth(0).mode == "OFFBOARD"
    finally:
        task.cancel()


async def test_set_mode_message_and_gcs_port() -> None:
    """SET_MODE (#11) is honoured and ACKed; a shared GCS port hears every vehicle."""
    port = free_base_port(3)
    gcs = await RawClient.open(("127.0.0.1", port + 2))
    fleet = SimFleet([Spawn((0.0, 0.0, -1.0)), Spawn((0.0, 2.0, -1.0))], base_port=port,
                     gcs_port=port + 2)
    try:
        await fleet.start()
        await wait_for(lambda: {m.get_srcSystem() for m in gcs.of_type("HEARTBEAT")} == {1, 2},
                       3.0, what="heartbeats of both vehicles on the GCS port")
        M = gcs.mavlink
        t = time.monotonic()
        gcs.send(gcs.mav.set_mode_encode(2, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3 << 16),
                 fleet.address(1))
        ack = await gcs.wait_message("COMMAND_ACK", 1.0, since=t)
        assert ack.command == M.MAV_CMD_DO_SET_MODE and ack.result == ACCEPTED
        assert fleet.truth(1).mode == "POSCTL" and fleet.truth(0).mode == "HOLD"
    finally:
        await fleet.stop()
        gcs.close()


async def test_timesync_mission_list_and_param_read_by_index(fleet_and_client) -> None:
    fleet, c0, _ = fleet_and_client
    t = time.monotonic()
    c0.send(c0.mav.timesync_encode(0, 123456789))
    reply = await c0.wait_message("TIMESYNC", 1.0, since=t, match=lambda m: m.tc1 != 0)
    assert reply.ts1 == 123456789 and reply.get_srcSystem() == 1
    c0.send(c0.mav.mission_request_list_encode(1, 1, 0))
    count = await c0.wait_message("MISSION_COUNT", 1.0, since=t)
    assert count.count == 0
    c0.send(c0.mav.param_request_read_encode(1, 1, b"", 0))
    value = await c0.wait_message("PARAM_VALUE", 1.0, since=t)
    assert value.param_index == 0 and value.param_id == "MPC_THR_HOVER"


async def test_a_runaway_vehicle_never_stops_the_fleet() -> None:
    """Telemetry that cannot be encoded (a vehicle 1e12 m away at 1 km/s: int32 and uint16
    overflow) is logged and dropped; the other vehicles keep flying and talking."""
    port = free_base_port(2)
    client = await RawClient.open(("127.0.0.1", port + 1))
    try:
        async with SimFleet([Spawn((0.0, 0.0, -1.0)), Spawn((0.0, 1.0, -1.0))],
                            base_port=port) as fleet:
            runaway = fleet.vehicles[0].physics
            runaway.x, runaway.vx = 1e12, 1000.0
            t_before = fleet.sim_time
            await asyncio.sleep(1.2)
            assert fleet.state == "running"
            assert fleet.sim_time - t_before > 1.0
            assert fleet.vehicles[0].dropped_messages > 0
            recent = [m for t, m in client.messages if t > time.monotonic() - 0.5]
            assert any(m.get_type() == "LOCAL_POSITION_NED" for m in recent)
    finally:
        client.close()


async def test_speaks_like_px4_mission_refusal_int32_sysid_low_takeoff(fleet_and_client) -> None:
    """MISSION upload / clear get a MISSION_ACK refusal (not silence); MAV_SYS_ID is an INT32
    sent byte-wise; a NAV_TAKEOFF below home climbs to MIS_TAKEOFF_ALT rather than refused."""
    import struct

    fleet, c0, c1 = fleet_and_client
    M = c0.mavlink
    t = time.monotonic()
    c0.send(c0.mav.mission_count_encode(1, 1, 3, 0))
    ack = await c0.wait_message("MISSION_ACK", 1.0, since=t)
    assert ack.type == M.MAV_MISSION_DENIED
    t = time.monotonic()
    c0.send(c0.mav.mission_clear_all_encode(1, 1, 0))
    ack = await c0.wait_message("MISSION_ACK", 1.0, since=t)
    assert ack.type == M.MAV_MISSION_DENIED
    t = time.monotonic()
    c0.send(c0.mav.param_request_read_encode(1, 1, b"MAV_SYS_ID", -1))
    value = await c0.wait_message(
        "PARAM_VALUE", 1.0, since=t, match=lambda m: m.param_id == "MAV_SYS_ID"
    )
    assert value.param_type == M.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", value.param_value))[0] == 1
    assert await c1.command(2, M.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
    home = fleet.vehicles[1].params.home_alt_m
    assert await c1.command(2, M.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), home - 5.0) == ACCEPTED
    assert fleet.truth(1).mode == "TAKEOFF"
    height = fleet.vehicles[1].params.takeoff_altitude
    await wait_for(lambda: fleet.truth(1).mode == "HOLD", 8.0, what="takeoff done")
    assert abs(-fleet.truth(1).position_ned[2] - height) < 0.2


async def test_a_flood_of_bad_packets_is_logged_once_per_period(fleet_and_client, caplog) -> None:
    fleet, c0, _ = fleet_and_client
    with caplog.at_level(logging.WARNING, logger="sim"):
        for k in range(500):
            thrust = 1.5 + k * 0.001  # a different value each time, the same fault
            c0.send(c0.mav.set_attitude_target_encode(0, 1, 1, 0b111, [1, 0, 0, 0], 0, 0, 0,
                                                      thrust))  # fmt: skip
            c0.send_raw(b"\xfd\x09\x00\x00\x00\x01\x01")  # truncated
            if k % 20 == 0:
                await asyncio.sleep(0.005)  # let the vehicle read (no socket overflow)
        await asyncio.sleep(0.5)
    vehicle = fleet.vehicles[0]
    assert vehicle.rejected_messages >= 100
    rejected = [m for m in caplog.messages if "rejected SET_ATTITUDE_TARGET" in m]
    truncated = [m for m in caplog.messages if "truncated frame" in m]
    assert len(rejected) == 1 and len(truncated) == 1
