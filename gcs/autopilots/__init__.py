"""Per-autopilot adapters, chosen from the vehicle's HEARTBEAT (see `gcs.autopilots.base`).

- `base.Autopilot`: generic (MAVSDK's actions), `px4.PX4`, `ardupilot.ArduPilot`.
- `autopilot_for(kind, ...)`: the adapter for MAVSDK's `Autopilot` enum name.
- `readiness.wait_ready`: wait for a position estimate, saying what is missing.
"""

from __future__ import annotations

import logging

from gcs.autopilots.ardupilot import ArduPilot
from gcs.autopilots.base import Autopilot, AutopilotChannel, finite_params
from gcs.autopilots.errors import AutopilotParameterError, VehicleNotReadyError
from gcs.autopilots.px4 import PX4
from gcs.autopilots.readiness import wait_ready

__all__ = [
    "ArduPilot",
    "Autopilot",
    "AutopilotChannel",
    "AutopilotParameterError",
    "PX4",
    "VehicleNotReadyError",
    "autopilot_for",
    "finite_params",
    "wait_ready",
]

logger = logging.getLogger(__name__)

ADAPTERS: dict[str, type[Autopilot]] = {"PX4": PX4, "ARDUPILOT": ArduPilot}
"""MAVSDK's `mavsdk.autopilot.Autopilot` names (from the HEARTBEAT's autopilot field)."""


def autopilot_for(
    kind: str, index: int = 0, gps: bool = True, hover_thrust: float = 0.5
) -> Autopilot:
    """The adapter of vehicle `index` whose HEARTBEAT says autopilot `kind` ("PX4",
    "ARDUPILOT", "GENERIC"); an unknown kind gets the generic one (MAVSDK's actions)."""
    adapter = ADAPTERS.get(kind.upper())
    if adapter is None:
        logger.warning(
            "vehicle %d: autopilot %s has no adapter: flown with MAVSDK's generic actions",
            index,
            kind,
        )
        adapter = Autopilot
    return adapter(gps=gps, hover_thrust=hover_thrust)
