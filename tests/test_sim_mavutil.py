"""pymavlink's own client (mavutil) flies a simulated vehicle and uses its parameters."""

from __future__ import annotations

import asyncio
import math
import struct
import threading
import time
from typing import Any

from conftest_sim import free_base_port, wait_for
from pymavlink import mavutil

from flightmath.attitude import GRAVITY
from flightmath.quaternion import quaternion_from_euler
from sim.autopilot.modes import MAIN_AUTO, MAIN_OFFBOARD, SUB_AUTO_LOITER, decode_custom_mode
from sim.fleet import SimFleet, Spawn
from sim.mavlink.param_protocol import PARAMS

M = mavutil.mavlink


class Reader:
    """Reads a mavutil connection on a thread (bounded by ``stop()``), keeping every message."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self.messages: list[tuple[float, Any]] = []
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is not None:
                with self._lock:
                    self.messages.append((time.monotonic(), m))

    def of_type(self, name: str, since: float = 0.0) -> list[Any]:
        with self._lock:
            return [m for t, m in self.messages if t >= since and m.get_type() == name]

    def timed(self, name: str, since: float = 0.0) -> list[tuple[float, Any]]:
        with self._lock:
            return [(t, m) for t, m in self.messages if t >= since and m.get_type() == name]

    async def ack(self, command: int, since: float, timeout: float = 2.0) -> int:
        def found() -> Any:
            acks = [m for m in self.of_type("COMMAND_ACK", since) if m.command == command]
            return acks[0] if acks else None

        return int((await wait_for(found, timeout, what=f"ACK of {command}")).result)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def _heartbeat_mode(reader: Reader, since: float) -> tuple[int, int] | None:
    beats = [m for m in reader.of_type("HEARTBEAT", since) if m.autopilot == M.MAV_AUTOPILOT_PX4]
    return decode_custom_mode(beats[-1].custom_mode) if beats else None


async def test_mavutil_offboard_attitude_and_failsafe() -> None:
    port = free_base_port()
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
    reader = Reader(conn)
    try:
        async with SimFleet([Spawn((0.0, 0.0, -2.0))], base_port=port) as fleet:
            hb = await wait_for(lambda: reader.of_type("HEARTBEAT"), 3.0, what="heartbeat")
            beat = hb[0]
            assert beat.type == M.MAV_TYPE_QUADROTOR
            assert beat.autopilot == M.MAV_AUTOPILOT_PX4
            assert beat.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            assert decode_custom_mode(beat.custom_mode) == (MAIN_AUTO, SUB_AUTO_LOITER)
            assert beat.get_srcSystem() == 1 and beat.get_srcComponent() == 1
            await asyncio.sleep(0.1)  # mavutil learns the reply address from the first packet

            t = time.monotonic()
            conn.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            assert await reader.ack(M.MAV_CMD_COMPONENT_ARM_DISARM, t) == M.MAV_RESULT_ACCEPTED

            # The setpoint stream (20 Hz) runs as a task so it can be stopped.
            hover = fleet.vehicles[0].params.hover_thrust
            target = {"pitch": 0.0, "thrust": hover}

            async def stream() -> None:
                for _ in range(400):  # bounded: 20 s at most
                    q = quaternion_from_euler(0.0, target["pitch"], 0.0)
                    conn.mav.set_attitude_target_send(
                        0, 1, 1, 0b111, q, 0.0, 0.0, 0.0, target["thrust"]
                    )
                    await asyncio.sleep(0.05)

            streamer = asyncio.create_task(stream())
            await asyncio.sleep(0.2)
            t = time.monotonic()
            conn.mav.command_long_send(
                1, 1, M.MAV_CMD_DO_SET_MODE, 0,
                M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAIN_OFFBOARD, 0, 0, 0, 0, 0,
            )
            assert await reader.ack(M.MAV_CMD_DO_SET_MODE, t) == M.MAV_RESULT_ACCEPTED
            await wait_for(
                lambda: _heartbeat_mode(reader, t) == (MAIN_OFFBOARD, 0), 2.0, what="OFFBOARD"
            )
            assert conn.flightmode == "OFFBOARD"

            pitch = math.radians(-10.0)
            target["pitch"], target["thrust"] = pitch, hover / math.cos(pitch)
            t_cmd = time.monotonic()
            await asyncio.sleep(1.6)
            samples = [
                (t, m.vx)
                for t, m in reader.timed("LOCAL_POSITION_NED", t_cmd + 0.4)
                if t <= t_cmd + 1.5
            ]
            assert len(samples) > 40
            n = len(samples)
            mt = sum(s[0] for s in samples) / n
            mv = sum(s[1] for s in samples) / n
            accel = sum((t - mt) * (v - mv) for t, v in samples) / sum(
                (t - mt) ** 2 for t, _ in samples
            )
            expected = GRAVITY * math.tan(math.radians(10.0))
            assert abs(accel - expected) < 0.1 * expected, accel
            attitude = reader.of_type("ATTITUDE")[-1]
            assert abs(attitude.pitch - pitch) < math.radians(1.0)

            # Setpoints stop: HOLD (AUTO LOITER) in the heartbeat within 1 s, then it stops.
            streamer.cancel()
            t_stop = time.monotonic()
            await wait_for(
                lambda: _heartbeat_mode(reader, t_stop) == (MAIN_AUTO, SUB_AUTO_LOITER),
                1.0,
                what="HOLD heartbeat",
            )
            assert fleet.vehicles[0].mode.name == "HOLD"
            # The switch itself happened offboard_timeout after the last setpoint (< 1 s).
            assert fleet.truth(0).mode == "HOLD"

            def stopped() -> bool:
                m = reader.of_type("LOCAL_POSITION_NED")[-1]
                return math.sqrt(m.vx**2 + m.vy**2 + m.vz**2) < 0.1

            await wait_for(stopped, 6.0, what="vehicle to stop")
    finally:
        reader.stop()
        conn.close()


async def test_mavutil_offboard_timeout_is_within_one_second() -> None:
    """Time from the last setpoint to the HOLD switch, on the vehicle's own clock."""
    port = free_base_port()
    async with SimFleet([Spawn((0.0, 0.0, -1.0))], base_port=port) as fleet:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        reader = Reader(conn)
        try:
            await wait_for(lambda: reader.of_type("HEARTBEAT"), 3.0, what="heartbeat")
            for _ in range(5):
                conn.mav.set_attitude_target_send(0, 1, 1, 0b111, [1, 0, 0, 0], 0, 0, 0, 0.5)
                await asyncio.sleep(0.05)
            t = time.monotonic()
            conn.mav.command_long_send(1, 1, M.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
            assert await reader.ack(M.MAV_CMD_DO_SET_MODE, t) == M.MAV_RESULT_ACCEPTED
            last = fleet.vehicles[0].setpoint
            assert last is not None
            await wait_for(lambda: fleet.truth(0).mode == "HOLD", 1.5, what="HOLD")
            switched = fleet.truth(0).t
            assert 0.45 <= switched - last.time <= 0.6
        finally:
            reader.stop()
            conn.close()


async def test_mavutil_parameters_list_read_and_set() -> None:
    port = free_base_port()
    async with SimFleet([Spawn((0.0, 0.0, -1.0))], base_port=port) as fleet:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255)
        reader = Reader(conn)
        try:
            await wait_for(lambda: reader.of_type("HEARTBEAT"), 3.0, what="heartbeat")
            t = time.monotonic()
            conn.mav.param_request_list_send(1, 1)
            values = await wait_for(
                lambda: (v := reader.of_type("PARAM_VALUE", t)) and len(v) >= len(PARAMS) and v,
                3.0,
                what="parameter list",
            )
            assert {v.param_count for v in values} == {len(PARAMS)}
            assert sorted(v.param_index for v in values) == list(range(len(PARAMS)))
            by_name = {v.param_id: v.param_value for v in values}
            assert by_name["MPC_THR_HOVER"] == 0.5
            assert by_name["COM_OF_LOSS_T"] == 0.5
            # MAV_SYS_ID is an INT32, sent byte-wise in the float field as PX4 does
            sysid = next(v for v in values if v.param_id == "MAV_SYS_ID")
            assert sysid.param_type == M.MAV_PARAM_TYPE_INT32
            assert struct.unpack("<i", struct.pack("<f", sysid.param_value))[0] == 1
            assert math.isclose(by_name["MPC_TILTMAX_AIR"], math.degrees(0.6), rel_tol=1e-6)

            # Set: the PARAM_VALUE echo carries the new value, and the vehicle uses it.
            t = time.monotonic()
            conn.mav.param_set_send(1, 1, b"MPC_THR_HOVER", 0.4, M.MAV_PARAM_TYPE_REAL32)
            echo = await wait_for(
                lambda: [v for v in reader.of_type("PARAM_VALUE", t)
                         if v.param_id == "MPC_THR_HOVER"],
                2.0,
                what="PARAM_VALUE echo",
            )
            assert math.isclose(echo[0].param_value, 0.4, rel_tol=1e-6)
            assert math.isclose(fleet.vehicles[0].params.hover_thrust, 0.4, rel_tol=1e-6)
            await asyncio.sleep(1.0)
            truth = fleet.truth(0)
            assert abs(truth.thrust - 0.4) < 0.02  # the hold controller now hovers at 0.4
            assert abs(truth.position_ned[2] + 1.0) < 0.1

            # An out-of-range value is refused: the echo repeats the value in force.
            t = time.monotonic()
            conn.mav.param_set_send(1, 1, b"MPC_THR_HOVER", 2.0, M.MAV_PARAM_TYPE_REAL32)
            echo = await wait_for(
                lambda: [v for v in reader.of_type("PARAM_VALUE", t)
                         if v.param_id == "MPC_THR_HOVER"],
                2.0,
                what="PARAM_VALUE echo",
            )
            assert math.isclose(echo[0].param_value, 0.4, rel_tol=1e-6)
            assert math.isclose(fleet.vehicles[0].params.hover_thrust, 0.4, rel_tol=1e-6)

            # Read one by name.
            t = time.monotonic()
            conn.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
            got = await wait_for(
                lambda: [v for v in reader.of_type("PARAM_VALUE", t)
                         if v.param_id == "COM_OF_LOSS_T"],
                2.0,
                what="PARAM_VALUE",
            )
            assert got[0].param_value == 0.5

            # mavutil's own parameter fetch fills conn.params.
            conn.param_fetch_all()
            await wait_for(lambda: len(conn.params) >= len(PARAMS), 3.0, what="param_fetch_all")
            assert math.isclose(conn.params["MPC_THR_HOVER"], 0.4, rel_tol=1e-6)
        finally:
            reader.stop()
            conn.close()
