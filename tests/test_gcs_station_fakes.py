"""The station tests' fakes do what they claim: virtual time jumps, a fake vehicle flies the
commanded acceleration, goes silent when killed, and leaves offboard on a failsafe."""

from __future__ import annotations

import asyncio
import time

import numpy as np
from station_fakes import FakeVehicle
from virtual_time import VirtualClock, run_virtual

from gcs.config.vehicles import VehicleConfig
from gcs.streaming.setpoints import FeedbackGains, setpoint_from_acceleration
from gcs.vehicles.session import LinkState


def test_virtual_time_jumps_to_the_next_timer() -> None:
    async def main(clock: VirtualClock) -> tuple[float, float]:
        start = clock()
        await asyncio.gather(asyncio.sleep(3600.0), asyncio.sleep(1.0))
        return start, clock()

    wall = time.perf_counter()
    start, end = run_virtual(main)
    assert end - start == 3600.0
    assert time.perf_counter() - wall < 1.0


def test_a_fake_vehicle_flies_the_commanded_acceleration_in_offboard_only() -> None:
    vehicle = VehicleConfig(url="fake://0", system_id=1, offset=np.array([1.0, 2.0, 0.0]))
    wanted = np.array([0.5, -0.25, 0.2])  # fleet frame [m/s^2]
    sp = setpoint_from_acceleration(0.0, wanted, np.zeros(3), 0.5, FeedbackGains())

    async def main(clock: VirtualClock) -> tuple[np.ndarray, np.ndarray, str]:
        fake = FakeVehicle(0, vehicle, clock, np.array([1.0, 2.0, 1.0]))
        await fake.connect()
        assert fake.send_attitude(sp.roll, sp.pitch, sp.yaw, sp.thrust)
        await asyncio.sleep(0.5)  # streaming, not in offboard: it hovers
        assert np.allclose(fake.telemetry.velocity_ned, 0.0)
        await fake.start_offboard()
        await asyncio.sleep(1.0)
        velocity = fake.telemetry.velocity_ned.copy()
        fake.kill()
        await asyncio.sleep(1.0)
        silent_since = clock() - fake.telemetry.last_update
        fake.failsafe("LAND")
        await fake.stop()
        assert fake.state is LinkState.STOPPED
        return velocity, np.array([silent_since]), fake.mode

    velocity_ned, silence, mode = run_virtual(main)
    # NED: north, east, down; one second of `wanted`
    assert np.allclose(velocity_ned, [0.5, -0.25, -0.2], atol=1e-6)
    assert 0.98 <= silence[0] <= 1.0
    assert mode == "LAND"
