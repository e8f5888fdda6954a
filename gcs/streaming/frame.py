"""One vehicle's state in the fleet frame, from its telemetry (x north, y east, z up).

With a fleet origin the position is the vehicle's global one converted
(`gcs.estimation.geodetic_frame`) plus its GPS correction (`gcs.estimation.gps_correction`),
else its local NED plus its `offset`; the velocity is its local NED one either way (the axes
agree), corrected against the positions' rate where `velocity_from_positions` says so
(`gcs.estimation.velocity_bias`, an observer: it must see every sample, so one `VehicleFrame`
per vehicle reads them all, in the setpoint streamer's loop).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from gcs.config.vehicles import VehicleConfig
from gcs.estimation.frames import ned_to_fleet, vector_ned_to_fleet
from gcs.estimation.geodetic_frame import geodetic_to_fleet
from gcs.estimation.velocity_bias import VelocityBiasObserver
from gcs.vehicles.session import Telemetry

Array = npt.NDArray[np.float64]


class VehicleFrame:
    """Maps one vehicle's telemetry into the fleet frame.

    Args:
        vehicle: Its configuration (offset, origin).
        velocity_from_positions: Correct its reported velocity by its slow disagreement with
            the positions' rate.
    """

    def __init__(self, vehicle: VehicleConfig, velocity_from_positions: bool = False) -> None:
        self.vehicle = vehicle
        self.bias = VelocityBiasObserver() if velocity_from_positions else None

    def state(self, tel: Telemetry) -> tuple[Array, Array]:
        """Position [m] and velocity [m/s] in the fleet frame (NaN without data)."""
        velocity = vector_ned_to_fleet(tel.velocity_ned)
        vehicle = self.vehicle
        if vehicle.origin is not None:
            position = geodetic_to_fleet(*tel.global_position, vehicle.origin)
            position = position + tel.gps_correction
        else:
            position = ned_to_fleet(tel.position_ned, vehicle.offset)
        if self.bias is not None:
            velocity = self.bias.observe(tel.position_time, position, velocity)
        return position, velocity
