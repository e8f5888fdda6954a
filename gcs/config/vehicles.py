"""The fleet's vehicles as the station flies them: each `VehicleConfig` (its MAVLink link,
frame offset or geodetic origin, hover thrust) and the `MavlinkNetwork`s they are reached on,
validated from the fleet file (gcs/config/fleet.py)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

STATION_SYSTEM_ID = 245
"""The station's own MAVLink system id unless a network sets another (MAVSDK's GCS default)."""
DEFAULT_NETWORK = "default"
"""The implicit network of the vehicles given by `url` (with `station.shared_mavsdk`)."""

@dataclass(frozen=True)
class MavlinkNetwork:
    """One MAVLink network: a system-id namespace reached through one MAVSDK instance.

    Attributes:
        name: Its name in the fleet file and the logs.
        connections: MAVSDK connection URLs the instance opens.
        station_system_id: The station's own system id on it (no vehicle may use it).
    """

    name: str
    connections: tuple[str, ...]
    station_system_id: int = STATION_SYSTEM_ID


@dataclass(frozen=True)
class VehicleConfig:
    """One vehicle of the fleet, identified by (network, system id).

    Attributes:
        url: MAVSDK connection URL, e.g. "udpin://127.0.0.1:14540" (for a vehicle on a declared
            network: the network's first connection, for the logs).
        system_id: MAVLink system id of its autopilot (1..255).
        offset: Its local NED origin in the fleet frame, shape (3,) [m] (without `origin`).
        hover_thrust: Normalised thrust in (0, 1) that holds altitude.
        network: The MAVLink network it is on; None: its own URL, through the station's
            shared MAVSDK instance when `station.shared_mavsdk` is on.
        origin: The fleet frame's geodetic origin (lat [deg], lon [deg], alt [m] AMSL); when
            set, the vehicle's fleet position comes from its global position, not `offset`.
        takeoff_height: Height above home [m] a landed vehicle takes off to when the fleet file
            gives it no `start` (None: up to its start's height).
        gps: It flies with GPS; false (indoor, motion capture): its autopilot's no-GPS modes.
    """

    url: str
    system_id: int
    offset: Array = field(default_factory=lambda: np.zeros(3))
    hover_thrust: float = 0.5
    network: MavlinkNetwork | None = None
    origin: tuple[float, float, float] | None = None
    takeoff_height: float | None = None
    gps: bool = True

    @property
    def label(self) -> str:
        """(network, system id) as the logs name it."""
        return f"{self.network.name if self.network else self.url}/{self.system_id}"
