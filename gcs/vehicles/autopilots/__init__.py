"""Per-autopilot adapters, chosen from the vehicle's HEARTBEAT (see `gcs.vehicles.autopilots.base`).

- `base.Autopilot`: generic (MAVSDK's actions), `px4.PX4`, `ardupilot.ArduPilot` (ArduCopter's
  modes and EKF flags in `ardupilot_modes`); the parameters each sets and reads back
  (`parameters`) and the failsafe braking each was measured to fly (`braking`).
- `autopilot_for(kind, ...)`: the adapter for an autopilot kind ("PX4", "ARDUPILOT", ...),
  `kind_of_heartbeat(autopilot)`: the kind a HEARTBEAT's autopilot field names.
- `readiness.wait_ready`: wait for a position estimate, saying what is missing.
- `mavsdk_channel`: the MAVSDK side of the channel (HEARTBEAT detection, explicit commands,
  parameters) that `gcs.vehicles.link.VehicleLink` wires in.
"""

from __future__ import annotations

import logging

from gcs.vehicles.autopilots.ardupilot import ArduPilot
from gcs.vehicles.autopilots.base import Autopilot, AutopilotChannel, finite_params
from gcs.vehicles.autopilots.errors import AutopilotParameterError, VehicleNotReadyError
from gcs.vehicles.autopilots.px4 import PX4
from gcs.vehicles.autopilots.readiness import wait_ready

__all__ = [
    "ArduPilot",
    "Autopilot",
    "AutopilotChannel",
    "AutopilotParameterError",
    "PX4",
    "VehicleNotReadyError",
    "autopilot_for",
    "finite_params",
    "kind_of_heartbeat",
    "wait_ready",
]

logger = logging.getLogger(__name__)

ADAPTERS: dict[str, type[Autopilot]] = {"PX4": PX4, "ARDUPILOT": ArduPilot}
"""The adapters by autopilot kind (MAVSDK's `mavsdk.autopilot.Autopilot` names)."""
MAV_AUTOPILOT_INVALID = 8
"""A HEARTBEAT of a component that is not a flight controller (gimbal, camera, GCS)."""
HEARTBEAT_KINDS = {12: "PX4", 3: "ARDUPILOT", 0: "GENERIC"}
"""MAV_AUTOPILOT values: PX4, ARDUPILOTMEGA, GENERIC."""


def kind_of_heartbeat(autopilot: int) -> str | None:
    """The autopilot kind a HEARTBEAT's `autopilot` field names; None for a component that is
    not an autopilot (MAV_AUTOPILOT_INVALID)."""
    if autopilot == MAV_AUTOPILOT_INVALID:
        return None
    return HEARTBEAT_KINDS.get(autopilot, f"MAV_AUTOPILOT {autopilot}")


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
