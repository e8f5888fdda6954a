"""VehicleLink.takeoff is measured against home and PX4's TAKEOFF -> HOLD, not the local origin."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from virtual_time import VirtualClock, run_virtual

from gcs.exceptions import VehicleCommandError
from gcs.vehicles.link import VehicleLink
from gcs.vehicles.session import LinkState


class _Action:
    """PX4's takeoff as seen in SITL: TAKEOFF, a climb to `altitude` above home, HOLD on the
    way (at 70 %), then the rest of the climb in HOLD."""

    def __init__(self, link: VehicleLink, stops_at: float | None = None) -> None:
        self.link = link
        self.altitude = 0.0
        self.stops_at = stops_at  # a vehicle that stops climbing there, still in TAKEOFF

    async def set_takeoff_altitude(self, altitude: float) -> None:
        self.altitude = altitude

    async def takeoff(self) -> None:
        asyncio.get_running_loop().create_task(self._climb())

    async def _climb(self) -> None:
        tel = self.link.telemetry
        home = float(tel.position_ned[2])
        tel.flight_mode, tel.armed, tel.landed_state = "TAKEOFF", True, "TAKING_OFF"
        top = self.altitude if self.stops_at is None else self.stops_at
        while -(tel.position_ned[2] - home) < top:
            await asyncio.sleep(0.1)
            tel.position_ned = tel.position_ned + np.array([0.0, 0.0, -0.1])
            tel.velocity_ned = np.array([0.0, 0.0, -1.0])
            if -(tel.position_ned[2] - home) > 0.7 * self.altitude and self.stops_at is None:
                tel.flight_mode, tel.landed_state = "HOLD", "IN_AIR"
        tel.velocity_ned = np.zeros(3)


def _link(clock: VirtualClock, home_z: float, stops_at: float | None = None) -> VehicleLink:
    link = VehicleLink(0, "udpin://0.0.0.0:14540", 1, clock=clock)
    link.telemetry.position_ned = np.array([0.0, 0.0, home_z])
    link.telemetry.velocity_ned = np.zeros(3)
    link.telemetry.flight_mode = "HOLD"
    link._action = _Action(link, stops_at)
    return link


def test_a_home_below_the_local_origin_is_airborne_when_px4_says_so() -> None:
    """Home 0.3 m below the local origin: PX4 climbs to 2 m above home, i.e. 1.7 m above the
    origin; main waited for 1.85 m above the origin and timed out after 30 s."""

    async def main(clock: VirtualClock) -> float:
        link = _link(clock, home_z=0.3)
        start = clock()
        await link.takeoff(2.0)
        assert link.state is LinkState.CONNECTED
        return clock() - start

    assert run_virtual(main) < 5.0


def test_a_takeoff_timeout_names_the_vehicle_and_what_it_saw() -> None:
    async def main(clock: VirtualClock) -> None:
        link = _link(clock, home_z=0.0, stops_at=0.8)
        await link.takeoff(2.0, timeout=10.0)

    with pytest.raises(VehicleCommandError) as info:
        run_virtual(main)
    message = str(info.value)
    assert message.startswith("vehicle 0: takeoff failed: not 2.00 m above home after 10 s")
    assert "saw mode TAKEOFF, landed state TAKING_OFF, 0.90 m above home" in message
