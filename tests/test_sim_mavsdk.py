"""MAVSDK (the real library) flies a simulated vehicle over loopback UDP."""

from __future__ import annotations

import asyncio
import math
import time
from typing import Any

import mavsdk.asyncio as mavsdk
import pytest
from conftest_sim import free_base_port, wait_for
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync, OffboardError
from mavsdk.asyncio.plugins.telemetry import (
    FlightMode,
    LandedState,
    TelemetryAsync,
)

from flightmath.attitude import GRAVITY
from sim.fleet import SimFleet, Spawn


class Latest:
    """Keeps the latest value (and a timed history) of a MAVSDK subscription."""

    def __init__(self, gen_factory) -> None:
        self.value: Any = None
        self.history: list[tuple[float, Any]] = []
        self._task = asyncio.create_task(self._collect(gen_factory))

    async def _collect(self, gen_factory) -> None:
        async for v in gen_factory():
            self.value = v
            self.history.append((time.monotonic(), v))
            if len(self.history) > 5000:
                del self.history[:1000]

    async def close(self) -> None:
        self._task.cancel()
        try:
            await self._task
        except asyncio.CancelledError:
            pass


def _fit_slope(samples: list[tuple[float, float]]) -> float:
    n = len(samples)
    mt = sum(t for t, _ in samples) / n
    mv = sum(v for _, v in samples) / n
    num = sum((t - mt) * (v - mv) for t, v in samples)
    den = sum((t - mt) ** 2 for t, _ in samples)
    return num / den


async def test_mavsdk_arm_takeoff_offboard_attitude_failsafe_land() -> None:
    port = free_base_port()
    async with SimFleet([Spawn((0.0, 0.0, 0.0), airborne=False)], base_port=port) as fleet:
        config = mavsdk.Configuration.create_with_component_type(
            mavsdk.ComponentType.GROUND_STATION
        )
        sdk = mavsdk.Mavsdk(config)
        try:
            await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await sdk.first_autopilot(timeout_s=10.0)
            assert system is not None
            telemetry = TelemetryAsync(system)
            action = ActionAsync(system)
            offboard = OffboardAsync(system)
            pv = Latest(telemetry.subscribe_position_velocity_ned)
            att = Latest(telemetry.subscribe_attitude_euler)
            landed = Latest(telemetry.subscribe_landed_state)
            position = Latest(telemetry.subscribe_position)
            try:
                await wait_for(
                    lambda: pv.value is not None and att.value is not None, 5.0, what="telemetry"
                )
                assert abs(pv.value.position.down_m) < 0.05
                assert abs(att.value.pitch_deg) < 0.5
                await wait_for(lambda: landed.value == LandedState.ON_GROUND, 3.0, what="landed")
                assert not await telemetry.armed()

                # Offboard without a setpoint stream is refused.
                with pytest.raises(OffboardError):
                    await offboard.start()

                await action.arm()
                await wait_for(lambda: fleet.truth(0).armed, 2.0, what="armed")
                await action.takeoff()
                await wait_for(
                    lambda: pv.value.position.down_m < -2.2, 8.0, what="takeoff altitude"
                )
                assert await telemetry.in_air()
                # GLOBAL_POSITION_INT agrees with LOCAL_POSITION_NED.
                assert position.value.relative_altitude_m == pytest.approx(
                    -pv.value.position.down_m, abs=0.1
                )
                await wait_for(
                    lambda: fleet.truth(0).mode == "HOLD"
                    and abs(pv.value.velocity.down_m_s) < 0.05,
                    8.0,
                    what="takeoff to finish in HOLD",
                )

                # Offboard with a level hover setpoint.
                hover = fleet.vehicles[0].params.hover_thrust
                await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, hover))
                await offboard.start()

                async def mode_is(mode: FlightMode) -> bool:
                    return await telemetry.flight_mode() == mode

                deadline = time.monotonic() + 2.0
                while not await mode_is(FlightMode.OFFBOARD):
                    assert time.monotonic() < deadline, "flight_mode never read OFFBOARD"
                    await asyncio.sleep(0.05)
                await asyncio.sleep(0.5)
                vdown0 = pv.value.velocity.down_m_s

                # Pitch -10 deg, thrust hover / cos(10 deg): level flight, a = g tan(10 deg) north.
                pitch = math.radians(10.0)
                await offboard.set_attitude(Attitude(0.0, -10.0, 0.0, hover / math.cos(pitch)))
                t_cmd = time.monotonic()
                await asyncio.sleep(1.6)
                samples = [
                    (t, v.velocity.north_m_s)
                    for t, v in pv.history
                    if t_cmd + 0.4 <= t <= t_cmd + 1.5
                ]
                assert len(samples) > 30, "position/velocity telemetry too sparse"
                accel = _fit_slope(samples)
                expected = GRAVITY * math.tan(pitch)
                print(f"MAVSDK pitch test: a_north = {accel:.3f} m/s^2 (g tan 10 = {expected:.3f})")
                assert abs(accel - expected) < 0.10 * expected
                assert abs(att.value.pitch_deg + 10.0) < 1.0
                assert abs(pv.value.velocity.down_m_s - vdown0) < 0.1  # level flight

                # Setpoints stop (the plugin that streams them is gone): HOLD within 1 s.
                offboard.destroy()
                t_stop = time.monotonic()
                while not await mode_is(FlightMode.HOLD):
                    assert time.monotonic() - t_stop < 1.0, "flight_mode did not read HOLD in 1 s"
                    await asyncio.sleep(0.02)
                assert fleet.truth(0).mode == "HOLD"

                def stopped() -> bool:
                    v = pv.value.velocity
                    return math.sqrt(v.north_m_s**2 + v.east_m_s**2 + v.down_m_s**2) < 0.1

                await wait_for(stopped, 6.0, what="vehicle to stop in HOLD")

                # Land and disarm.
                await action.land()
                await wait_for(lambda: not fleet.truth(0).armed, 10.0, what="landed and disarmed")
                assert fleet.truth(0).landed
                with pytest.raises(ActionError):
                    await action.land()  # landed and disarmed: DENIED
            finally:
                for sub in (pv, att, landed, position):
                    await sub.close()
        finally:
            sdk.destroy()
