"""FLEET.toml: the real fleet the daemon (`swarm-gcs serve`) flies.

    name = "lab"                      # used in logs and in the zenoh key prefix
    origin = [47.397742, 8.545594, 488.0]  # optional [deg, deg, m AMSL]: the fleet frame's
                                      # x = y = z = 0; positions then come from each vehicle's
                                      # global position (GPS vehicles; see
                                      # gcs.estimation.geodetic_frame)
    duration = 0.0                    # [s] optional: stop (hold/land) after this; 0 = until stopped
    goal_tolerance = 0.05             # [m] optional, as in scenarios
    waypoint_period = 4.0             # [s] optional, as in scenarios

    [station]                         # every key optional
    setpoint_rate = 50.0              # [Hz] attitude setpoints per vehicle
    kp = 4.0                          # [1/s^2] position feedback gain
    kd = 3.5                          # [1/s] velocity feedback gain
    max_acc = 4.0                     # [m/s^2] per-axis clip of the commanded acceleration
    max_tilt = 35.0                   # [deg] largest roll/pitch sent
    estimate_hover_thrust = false     # refine hover_thrust online from the observed acceleration
    lost_timeout = 1.5                # [s] without telemetry -> vehicle lost
    lost_coast = 1.0                  # [s] a lost vehicle is also assumed to coast this long
    connect_timeout = 15.0            # [s] to wait for each vehicle's first heartbeat
    ready_timeout = 90.0              # [s] then for its position estimate (ArduCopter: GPS ~40 s)
    deadline_fraction = 0.8           # a replan must finish within this * replan_period
    takeoff_altitude = 2.0            # [m] default start height above a landed vehicle's origin
    land_at_end = false               # at the end: land (true) or hold (false)
    zenoh = true                      # listen for goal changes on zenoh
                                      # (see gcs.station.operator.goals)
    zenoh_listen = "tcp/127.0.0.1:7447"   # zenoh endpoint to listen on ("" = zenoh defaults)
    zenoh_connect = ""                # onboard: a zenoh router to connect to ("" = none)
    zenoh_config = ""                 # onboard: the station's zenoh JSON5 (its credentials)
    shared_mavsdk = true              # one MAVSDK instance for all vehicles (else one each)
    planner_process = true            # plan in a worker process (else in a thread)
    planners = "inprocess"            # "inprocess" (as planner_process says), "processes" (one
                                      # agent process per drone here) or "zenoh" (external
                                      # `swarm-gcs agent`s; the station waits for them)
    planners_zenoh = ""               # zenoh JSON5 for the agents' session ("" = a router on
                                      # planners_listen, multicast scouting off)
    planners_listen = "tcp/127.0.0.1:7448"  # where that router listens
    position_uncertainty = 0.0        # [m] a vehicle's position error when its autopilot
                                      # reports no estimate accuracy (see gcs.estimation.margin)
    stall_timeout = 0.5               # [s] station loop without a fresh setpoint -> offboard
                                      # streams stopped (0 = off; see gcs.streaming.loop_watchdog)
    estimate_acceleration_bias = true  # offset-free tracking: each vehicle's observed constant
                                      # disturbance taken off its commands (see
                                      # gcs.tracking.disturbance)
    gps_correction = "off"            # with origin: "altitude" or "position" (all axes) held
                                      # to the raw GPS on average (see
                                      # gcs.estimation.gps_correction)
    velocity_from_positions = true    # remove the reported velocity's slow error against the
                                      # positions (PX4's EKF: up to 0.9 m/s;
                                      # gcs.estimation.velocity_bias)
    streamer = "process"              # where the setpoint streams run: "process" (a process of
                                      # its own that owns the vehicle links: a stalled station
                                      # cannot stop them) or "inprocess" (gcs.streaming)
    resume_after_failsafe = true      # a vehicle whose failsafe the station caused (a link or
                                      # station outage) is replanned from where it is and put
                                      # back in offboard once the link is back; never one a
                                      # pilot or another ground station took over
    execution = "central"             # "onboard": each drone's companion flies it
                                      # (`swarm-gcs onboard FLEET.toml --drone I`), the station
                                      # supervises over zenoh (gcs.onboard)
    on_station_loss = "continue"      # onboard: the companions "continue" or "hold" when the
                                      # station goes silent
    tracking_lead = 0.06              # [s] the plans' accelerations commanded this early: the
                                      # vehicles' response lag (gcs.streaming.setpoints)
    response_lag = 0.0                # [s] > 0: the feedback on each vehicle's state
                                      # predicted this far ahead from its last commands,
                                      # instead of the lead (gcs.tracking.prediction)
    response_lag_vertical = 0.0       # [s] the same for the vertical axis (the thrust's)
    observe_positions = false         # the observer (and the velocity flown on) from the
                                      # positions alone, not the reported velocity
    widen_tracking_margin = true      # a vehicle off its plan by more than half the tracking
                                      # margin has its pairs planned wider (gcs.tracking.margins)

    [planner]                         # as in scenarios (planner.config.PlannerConfig)
    [graph]                           # as in scenarios
    [world]                           # as in scenarios (planner/scenarios/world.py); the
                                      # default floor is z = 0.5 m, the fleet frame's z = 0
                                      # being the ground; `serve` checks every vehicle against
                                      # it before take-off (gcs/station/area_check.py)
    [failsafe]                        # as in scenarios (planner/scenarios/failsafe_table.py),
                                      # but kind "none" unless given: a real autopilot's
                                      # braking is its own, not the simulator's

    [[networks]]                      # optional: a MAVLink network, one system-id namespace
    name = "radio1"                   # (one MAVSDK instance each)
    connections = ["udpin://0.0.0.0:14540"]   # MAVSDK connection URLs
    system_id = 245                   # the station's own system id on it (default 245)

    [[vehicles]]
    url = "udpin://0.0.0.0:14540"     # MAVSDK connection URL (or `network = "radio1"`)
    system_id = 1                     # MAVLink system id of the autopilot (unique on its network)
    offset = [0.0, 0.0, 0.0]          # [m] its local NED origin in the fleet frame (x N, y E, z up)
    hover_thrust = 0.5                # normalised thrust that holds altitude
    gps = true                        # false: no GPS (indoor, motion capture): ArduPilot
                                      # vehicles then fly GUIDED_NOGPS (see gcs.vehicles.autopilots)
    start = [0.0, 0.0, 2.0]           # [m] optional, fleet frame: where a landed vehicle takes off
                                      # to (default offset + [0, 0, takeoff_altitude])
    goal = [1.0, 0.0, 2.0]            # [m] fleet frame
    waypoints = [[0.5, 0.5, 2.0]]     # optional, visited before goal

A vehicle is identified by (network, system id). Vehicles given a `url` instead of a `network`
(the older form) share one implicit network named "default" (all their URLs on one MAVSDK
instance) when `station.shared_mavsdk` is on, else each URL is a network of its own.

The keys are the fields of `FleetFile`: a scenario's `Settings` (so [planner], [graph] and the
drone keys of each vehicle are the scenario format's, planner.scenarios.scenario) plus the
station's; planner.scenarios.reader reads them, and every mistake raises
`FleetConfigError(path, key, expected, got)` before any vehicle is touched.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import numpy.typing as npt
from annotated_types import Gt, Interval, Lt, MinLen

from gcs.config.mavlink_urls import URL_EXAMPLE, check_url
from gcs.config.station import AtLeast0, StationConfig
from gcs.config.vehicles import DEFAULT_NETWORK, STATION_SYSTEM_ID, MavlinkNetwork, VehicleConfig
from gcs.exceptions import FleetConfigError
from planner.config import Expect, NetworkConfig
from planner.scenarios import reader
from planner.scenarios.scenario import (
    RAW,
    DroneTable,
    NonEmpty,
    Scenario,
    Settings,
    Vector,
    Waypoints,
    scenario_of,
)
from planner.world import FLEET_GROUND

Array = npt.NDArray[np.float64]

MIN_REPLAN_PERIOD = 0.05
"""[s] Shortest replan period accepted: a request, its ADMM rounds and the answer take tens of
milliseconds even for two drones, so a shorter period would miss every deadline."""

SystemId = Annotated[int, Interval(ge=1, le=255), Expect("an integer in 1..255")]


@dataclass(frozen=True)
class FleetConfig:
    """A validated fleet file.

    Attributes:
        name: Fleet name (logs, zenoh key prefix).
        vehicles: One per drone, in the scenario's drone order.
        station: Ground-station settings.
        scenario: Planner, graph and the drones' starts, goals and waypoints (fleet frame).
        duration: Flight time [s], or None to fly until stopped.
        source: The file it came from.
        networks: The MAVLink networks, declared and implicit.
        origin: The fleet frame's geodetic origin (lat [deg], lon [deg], alt [m] AMSL), or None
            (positions from each vehicle's local NED plus its `offset`).
    """

    name: str
    vehicles: tuple[VehicleConfig, ...]
    station: StationConfig
    scenario: Scenario
    duration: float | None
    source: str
    networks: tuple[MavlinkNetwork, ...] = ()
    origin: tuple[float, float, float] | None = None


Origin = Annotated[
    tuple[
        Annotated[float, Interval(ge=-90, le=90)],
        Annotated[float, Interval(ge=-180, le=180)],
        Annotated[float, Interval(ge=-1000, le=10000)],
    ],
    Expect(
        "[latitude_deg, longitude_deg, altitude_m_amsl] (-90 <= latitude <= 90, "
        "-180 <= longitude <= 180, -1000 <= altitude <= 10000)"
    ),
]
Url = Annotated[str, Expect(URL_EXAMPLE)]


@dataclass(frozen=True, kw_only=True)
class NetworkTable:
    """One [[networks]] table as written."""

    name: NonEmpty
    connections: Annotated[tuple[Url, ...], MinLen(1), Expect("a non-empty list of URLs")]
    system_id: SystemId = STATION_SYSTEM_ID


@dataclass(frozen=True, kw_only=True)
class VehicleTable:
    """One [[vehicles]] table as written: its link, and its drone keys as in scenarios."""

    url: Url | None = None
    network: str | None = None
    system_id: SystemId
    offset: Vector = (0.0, 0.0, 0.0)
    hover_thrust: Annotated[float, Gt(0), Lt(1)] = 0.5
    gps: bool = True
    start: Vector | None = None
    goal: Vector | None = None
    waypoints: Waypoints = ()


@dataclass(frozen=True, kw_only=True)
class FleetFile(Settings):
    """A fleet file as written: a scenario's settings, the station's and the vehicles."""

    name: NonEmpty | None = None
    duration: AtLeast0 = 0.0
    origin: Origin | None = None
    station: StationConfig = field(default_factory=StationConfig)
    networks: tuple[NetworkTable, ...] = ()
    vehicles: Annotated[tuple[VehicleTable, ...], MinLen(1)]


def load_fleet_config(path: str | Path) -> FleetConfig:
    """Read and validate a FLEET.toml.

    Raises:
        FleetConfigError: naming the file, the key and what was expected.
    """
    return parse_fleet_config(reader.read_toml(path, FleetConfigError), str(path))


def parse_fleet_config(data: Mapping[str, Any], source: str = "<memory>") -> FleetConfig:
    """Validate a fleet document already read from TOML (or built as a dict)."""

    def build(file: FleetFile, document: Mapping[str, Any]) -> FleetConfig:
        return _Fleet(source).fleet(file, document)

    return reader.load(data, FleetFile, build, source, FleetConfigError, raw=RAW)


class _Fleet:
    """The checks of one fleet file that span keys (networks, URLs, system ids)."""

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, expected: str, got: object = None) -> FleetConfigError:
        return FleetConfigError(self.source, key, expected, got)

    def url(self, url: str, key: str) -> str:
        problem = check_url(url)
        if problem is not None:
            raise self.error(key, problem.expected, url)
        return url

    def networks(self, tables: tuple[NetworkTable, ...]) -> dict[str, MavlinkNetwork]:
        networks: dict[str, MavlinkNetwork] = {}
        seen_urls: dict[str, str] = {}
        for n, table in enumerate(tables):
            prefix = f"networks[{n}]"
            if table.name in networks:
                raise self.error(prefix + ".name", "a name no other network has", table.name)
            for k, url in enumerate(table.connections):
                self.url(url, f"{prefix}.connections[{k}]")
                if url in seen_urls:
                    raise self.error(
                        f"{prefix}.connections[{k}]",
                        f"a URL not used by network {seen_urls[url]!r}",
                        url,
                    )
                seen_urls[url] = table.name
            networks[table.name] = MavlinkNetwork(table.name, table.connections, table.system_id)
        return networks

    def vehicle_networks(
        self, file: FleetFile, declared: dict[str, MavlinkNetwork]
    ) -> tuple[list[str], dict[str, MavlinkNetwork]]:
        """Each vehicle's network's name, and every network: declared ones, or implicit ones
        from the vehicles' URLs."""
        declared_urls = {u: net.name for net in declared.values() for u in net.connections}
        names = []
        for n, vehicle in enumerate(file.vehicles):
            prefix = f"vehicles[{n}]"
            if vehicle.network is not None:
                if vehicle.url is not None:
                    raise self.error(
                        prefix + ".url",
                        "no url on a vehicle that names its network (the network has them)",
                        vehicle.url,
                    )
                if vehicle.network not in declared:
                    known = ", ".join(repr(k) for k in declared) or "none declared"
                    raise self.error(
                        prefix + ".network", f"a [[networks]] name ({known})", vehicle.network
                    )
                names.append(vehicle.network)
                continue
            if vehicle.url is None:
                raise self.error(prefix + ".url", URL_EXAMPLE)
            url = self.url(vehicle.url, prefix + ".url")
            if url in declared_urls:
                raise self.error(
                    prefix + ".url",
                    f'network = "{declared_urls[url]}" (this URL is one of its connections)',
                    url,
                )
            names.append(DEFAULT_NETWORK if file.station.shared_mavsdk else url)
        implicit: dict[str, list[str]] = {}
        for name, vehicle in zip(names, file.vehicles):
            if name not in declared and vehicle.url not in implicit.setdefault(name, []):
                implicit[name].append(str(vehicle.url))
        networks = dict(declared)
        networks.update({name: MavlinkNetwork(name, tuple(u)) for name, u in implicit.items()})
        return names, networks

    def vehicles(
        self, file: FleetFile, names: list[str], networks: dict[str, MavlinkNetwork]
    ) -> tuple[tuple[VehicleConfig, ...], list[DroneTable]]:
        vehicles, drones = [], []
        seen: dict[tuple[str, int], int] = {}
        takeoff = file.station.takeoff_altitude
        for n, (vehicle, name) in enumerate(zip(file.vehicles, names)):
            key = f"vehicles[{n}]"
            network, sysid = networks[name], vehicle.system_id
            if sysid == network.station_system_id:
                raise self.error(
                    key + ".system_id",
                    f"an id other than the station's own ({sysid}) on network {name!r}",
                    sysid,
                )
            if (name, sysid) in seen:
                fix = (
                    "give each autopilot its own MAV_SYS_ID, or put them on different [[networks]]"
                )
                raise self.error(
                    key + ".system_id",
                    f"a system id unique on network {name!r} (vehicles[{seen[name, sysid]}] has "
                    f"it; {fix})",
                    sysid,
                )
            seen[name, sysid] = n
            if not vehicle.gps and file.origin is not None:
                raise self.error(
                    key + ".gps",
                    "true while the fleet file has an `origin` (a vehicle without GPS has no "
                    "global position: drop `origin` and give `offset`s)",
                    vehicle.gps,
                )
            offset = np.array(vehicle.offset, dtype=float)
            vehicles.append(
                VehicleConfig(
                    vehicle.url or network.connections[0],
                    sysid,
                    offset,
                    vehicle.hover_thrust,
                    network,
                    file.origin,
                    None if vehicle.start is not None else takeoff,
                    gps=vehicle.gps,
                )
            )
            start = vehicle.start
            if start is None and file.origin is not None and vehicle.goal is not None:
                # where it stands is known only once connected (its global position): the goal
                # stands in for the start (only the start-distance warning reads it)
                start = vehicle.goal
            if start is None:
                start = tuple(offset + np.array([0.0, 0.0, takeoff]))  # type: ignore[assignment]
            drones.append(DroneTable(start=start, goal=vehicle.goal, waypoints=vehicle.waypoints))
        return tuple(vehicles), drones

    def fleet(self, file: FleetFile, document: Mapping[str, Any]) -> FleetConfig:
        name = file.name if file.name is not None else Path(self.source).stem
        if not name.strip():
            raise self.error("name", "a non-empty string", name)
        if "/" in name or any(c in name for c in "*?$#"):
            raise self.error(
                "name", "a name without '/', '*', '?', '$', '#' (a zenoh key part)", name
            )
        names, networks = self.vehicle_networks(file, self.networks(file.networks))
        vehicles, drones = self.vehicles(file, names, networks)
        scenario = scenario_of(
            file,
            document,
            drones,
            name=name,
            duration=file.duration or 1.0,
            network=NetworkConfig(),
            source=self.source,
            error=FleetConfigError,
            prefix="vehicles",
            ground=FLEET_GROUND,
            # None modelled unless the file says: real autopilots' envelopes are their own.
            failsafe="none",
        )
        period = scenario.planner.replan_period
        if period < MIN_REPLAN_PERIOD:
            raise self.error(
                "planner.replan_period",
                f"a period >= {MIN_REPLAN_PERIOD:g} s (a replan takes tens of milliseconds; "
                "0.2 to 1.0 s works)",
                period,
            )
        return FleetConfig(
            name=name,
            vehicles=vehicles,
            station=file.station,
            scenario=scenario,
            duration=file.duration or None,
            source=self.source,
            networks=tuple(networks.values()),
            origin=file.origin,
        )
