"""PX4: MAVSDK's actions fit it as they are (OFFBOARD, HOLD, TAKEOFF; thrust normalised).

Its takeoff (TAKEOFF then HOLD, measured against home) stays in
`gcs.vehicles.link.VehicleLink.takeoff`, which PX4 SITL shaped.
"""

from __future__ import annotations

from gcs.vehicles.autopilots.base import Autopilot


class PX4(Autopilot):
    """PX4 (HEARTBEAT autopilot MAV_AUTOPILOT_PX4); also our simulator, which imitates it."""

    name = "PX4"
