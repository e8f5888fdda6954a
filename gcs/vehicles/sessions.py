"""The station's default `SessionFactory`: MAVSDK vehicle links, one MAVSDK instance per
MAVLink network."""

from __future__ import annotations

from collections.abc import Callable

from gcs.config.station import StationConfig
from gcs.config.vehicles import DEFAULT_NETWORK, VehicleConfig
from gcs.estimation.gps_correction import GpsCorrection
from gcs.vehicles.link import VehicleLink
from gcs.vehicles.mavsdk_hub import MavsdkHub


class MavsdkSessions:
    """The station's default `SessionFactory`: one `VehicleLink` per vehicle, one MAVSDK
    instance (`MavsdkHub`) per MAVLink network. A vehicle configured without a network (built
    in code) shares the "default" instance when `station.shared_mavsdk` is set, else has its
    own."""

    def __init__(self, station: StationConfig) -> None:
        self.connect_timeout = station.connect_timeout
        self.ready_timeout = station.ready_timeout
        self.shared = station.shared_mavsdk
        self.gps_correction = station.gps_correction
        self.hubs: dict[str, MavsdkHub] = {}

    def hub_of(self, vehicle: VehicleConfig) -> MavsdkHub | None:
        network = vehicle.network
        if network is None and not self.shared:
            return None
        name = DEFAULT_NETWORK if network is None else network.name
        if name not in self.hubs:
            self.hubs[name] = (
                MavsdkHub()
                if network is None
                else MavsdkHub(network.connections, network.station_system_id)
            )
        return self.hubs[name]

    def create(self, index: int, vehicle: VehicleConfig, clock: Callable[[], float]) -> VehicleLink:
        return VehicleLink(
            index,
            vehicle.url,
            vehicle.system_id,
            connect_timeout=self.connect_timeout,
            clock=clock,
            hub=self.hub_of(vehicle),
            follow_global=vehicle.origin is not None,
            gps=vehicle.gps,
            hover_thrust=vehicle.hover_thrust,
            ready_timeout=self.ready_timeout,
            gps_correction=GpsCorrection(self.gps_correction)
            if self.gps_correction != "off" and vehicle.origin is not None
            else None,
        )

    def close(self) -> None:
        for hub in self.hubs.values():
            hub.close()
        self.hubs.clear()
