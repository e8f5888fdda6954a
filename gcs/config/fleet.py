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
                                      # (see gcs.station.goal_listener)
    zenoh_listen = "tcp/127.0.0.1:7447"   # zenoh endpoint to listen on ("" = zenoh defaults)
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
                                      # streams stopped (0 = off; see gcs.station.loop_watchdog)
    estimate_acceleration_bias = false  # take each vehicle's observed acceleration error off
                                      # its commands (real autopilots; see gcs.station.setpoints)
    gps_correction = "off"            # with origin: "altitude" or "position" (all axes) held
                                      # to the raw GPS on average (see
                                      # gcs.estimation.gps_correction)
    velocity_from_positions = true    # remove the reported velocity's slow error against the
                                      # positions (PX4's EKF: up to 0.9 m/s;
                                      # gcs.estimation.velocity_bias)

    [planner]                         # as in scenarios (planner.config.PlannerConfig)
    [graph]                           # as in scenarios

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

Every mistake raises `FleetConfigError(path, key, expected, got)` before any vehicle is touched;
the planner, graph and drone keys are validated by
`planner.scenarios.scenario.parse_scenario` and its errors reported against the fleet file's
keys (drones[i] -> vehicles[i]).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.config.mavlink_urls import check_url
from gcs.exceptions import FleetConfigError
from planner.exceptions import ScenarioError
from planner.scenarios.scenario import Scenario, parse_scenario
from planner.scenarios.toml_tables import TableParser, read_toml

Array = npt.NDArray[np.float64]

TOP_KEYS = (
    "name",
    "description",
    "duration",
    "goal_tolerance",
    "waypoint_period",
    "station",
    "planner",
    "graph",
    "vehicles",
    "networks",
    "origin",
    "failsafe",
)
VEHICLE_KEYS = (
    "url", "network", "system_id", "offset", "hover_thrust", "start", "goal", "waypoints",
    "gps",
)  # fmt: skip
NETWORK_KEYS = ("name", "connections", "system_id")
STATION_SYSTEM_ID = 245
"""The station's own MAVLink system id unless a network sets another (MAVSDK's GCS default)."""
DEFAULT_NETWORK = "default"
"""The implicit network of the vehicles given by `url` (with `station.shared_mavsdk`)."""
MIN_REPLAN_PERIOD = 0.05
"""[s] Shortest replan period accepted: a request, its ADMM rounds and the answer take tens of
milliseconds even for two drones, so a shorter period would miss every deadline."""


@dataclass(frozen=True)
class StationConfig:
    """Ground-station settings (FLEET.toml `[station]`; `swarm-gcs sim` uses the defaults).

    Attributes:
        setpoint_rate: Attitude setpoints per vehicle per second [Hz].
        kp: Position feedback gain [1/s^2].
        kd: Velocity feedback gain [1/s].
        max_acc: Per-axis clip of the commanded acceleration [m/s^2].
        max_tilt: Largest roll or pitch sent [deg].
        estimate_hover_thrust: Refine each vehicle's hover thrust online.
        lost_timeout: Time without telemetry after which a vehicle is lost [s].
        lost_coast: A lost vehicle is also planned around as coasting at its last velocity for
            this long [s] (besides its last known position).
        connect_timeout: Time to wait for each vehicle's first heartbeat [s].
        ready_timeout: Time to wait after it for each vehicle's position estimate [s].
        deadline_fraction: A replan must be done within this fraction of replan_period.
        takeoff_altitude: Default start height above a landed vehicle's origin [m].
        land_at_end: Land at the end of the flight (else hold).
        zenoh: Listen for goal changes on zenoh (serve only).
        zenoh_listen: Zenoh endpoint the daemon listens on, e.g. "tcp/127.0.0.1:7447"
            ("" = zenoh's defaults).
        shared_mavsdk: One MAVSDK instance for every vehicle (cheaper, see
            gcs.vehicles.mavsdk_hub.MavsdkHub) rather than one per vehicle.
        planner_process: Run the planner in a worker process (its own GIL and core, see
            gcs.planning.planner_process) rather than a thread of the station's process.
        tracking_margin: Distance [m] the planner keeps (and certifies) on top of
            min_separation, for the vehicles' tracking error (both vehicles of a pair). 0.1 m:
            in the simulator's 24-drone sphere swap the truth came 0.01-0.03 m inside the
            planned separation in five runs and 0.072 m in one (a hard acceleration reversal
            at the closest approach), which 0.05 m let through to 0.38 m of 0.4.
        planners: Where the agents run: "inprocess" (one FleetPlanner, in a worker process as
            `planner_process` says), "processes" (one `swarm-gcs agent` process per drone on
            loopback, started and stopped by the station) or "zenoh" (external agents over
            zenoh: the station waits for their liveliness tokens, gcs/planning/zenoh_planner.py).
        planners_zenoh: Path of the zenoh JSON5 config of the station's planner session
            ("" = a router listening on `planners_listen`, multicast scouting off).
        planners_listen: Endpoint of that router, e.g. "tcp/0.0.0.0:7448".
        position_uncertainty: A vehicle's position error [m] (1 sigma, 3-D) when its autopilot
            reports no estimate accuracy; the planner's separation grows by the estimation
            margin (see gcs.estimation.margin).
        stall_timeout: Time [s] without a fresh setpoint from the station's loop after which
            the loop watchdog stops the offboard streams (0: no watchdog;
            gcs.station.loop_watchdog).
        estimate_acceleration_bias: Estimate each vehicle's horizontal acceleration error
            online and take it off the commands (gcs.station.setpoints.AccelerationBiasEstimator).
        gps_correction: With an `origin`, hold each vehicle's estimated "altitude" or
            "position" (all axes) to its raw GPS fix on average, or "off"
            (gcs.estimation.gps_correction: EKF drift in PX4 SITL).
        velocity_from_positions: Correct each vehicle's reported velocity by its slow
            disagreement with the rate of its positions (gcs.estimation.velocity_bias).
    """

    setpoint_rate: float = 50.0
    kp: float = 4.0
    kd: float = 3.5
    max_acc: float = 4.0
    max_tilt: float = 35.0
    estimate_hover_thrust: bool = False
    lost_timeout: float = 1.5
    lost_coast: float = 1.0
    connect_timeout: float = 15.0
    ready_timeout: float = 90.0
    deadline_fraction: float = 0.8
    takeoff_altitude: float = 2.0
    land_at_end: bool = False
    zenoh: bool = True
    zenoh_listen: str = ""
    shared_mavsdk: bool = True
    planner_process: bool = True
    tracking_margin: float = 0.1
    planners: str = "inprocess"
    planners_zenoh: str = ""
    planners_listen: str = "tcp/127.0.0.1:7448"
    position_uncertainty: float = 0.0
    stall_timeout: float = 0.5
    estimate_acceleration_bias: bool = False
    gps_correction: str = "off"
    velocity_from_positions: bool = True


PLANNERS = ("inprocess", "processes", "zenoh")
"""Where the planner agents run (`StationConfig.planners`)."""
GPS_CORRECTIONS = ("off", "altitude", "position")
"""What `StationConfig.gps_correction` may say (gcs.estimation.gps_correction)."""
STATION_CHOICES = {"planners": PLANNERS, "gps_correction": GPS_CORRECTIONS}
"""The [station] keys that take one of a few strings, and those strings."""

STATION_KEYS = tuple(f.name for f in fields(StationConfig))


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


def load_fleet_config(path: str | Path) -> FleetConfig:
    """Read and validate a FLEET.toml.

    Raises:
        FleetConfigError: naming the file, the key and what was expected.
    """
    try:
        data = read_toml(path)
    except ScenarioError as e:
        raise FleetConfigError(e.path, e.key, e.expected, e.got) from e
    return parse_fleet_config(data, str(path))


def parse_fleet_config(data: Mapping[str, Any], source: str = "<memory>") -> FleetConfig:
    """Validate a fleet document already read from TOML (or built as a dict)."""
    return _FleetParser(source).fleet(data)


class _FleetParser(TableParser):
    def error(self, key: str, expected: str, got: object = None) -> FleetConfigError:
        return FleetConfigError(self.source, key, expected, got)

    def station(self, value: Any) -> StationConfig:
        value = self.table(value, "station")
        self.check_keys(value, STATION_KEYS, "station.")
        defaults = StationConfig()
        values: dict[str, Any] = {}
        positive = {
            "kp",
            "kd",
            "setpoint_rate",
            "max_acc",
            "lost_timeout",
            "connect_timeout",
            "ready_timeout",
            "takeoff_altitude",
        }
        for key, raw in value.items():
            full = "station." + key
            default = getattr(defaults, key)
            if key in STATION_CHOICES:
                choices = STATION_CHOICES[key]
                if raw not in choices:
                    raise self.error(full, " or ".join(f'"{c}"' for c in choices), raw)
                values[key] = raw
            elif key == "planners_zenoh":
                if not isinstance(raw, str):
                    raise self.error(full, "the path of a zenoh JSON5 file", raw)
                values[key] = raw
            elif isinstance(default, str):
                if not isinstance(raw, str):
                    raise self.error(full, "a string", raw)
                if raw and "/" not in raw:
                    raise self.error(full, 'a zenoh endpoint such as "tcp/127.0.0.1:7447"', raw)
                values[key] = raw
            elif isinstance(default, bool):
                if not isinstance(raw, bool):
                    raise self.error(full, "true or false", raw)
                values[key] = raw
            elif key == "deadline_fraction":
                values[key] = self.bounded(raw, full, 0.0, 1.0, low_open=True)
            elif key == "max_tilt":
                values[key] = self.bounded(raw, full, 0.0, 80.0, low_open=True)
            elif key == "setpoint_rate":
                values[key] = self.bounded(raw, full, 2.0, 500.0, low_open=True)
            elif key in ("kp", "kd"):
                # zero gains fly the plan open loop: any error grows without bound
                values[key] = self.bounded(raw, full, 0.0, low_open=True)
            elif key in positive:
                values[key] = self.bounded(raw, full, 0.0, low_open=True)
            else:
                values[key] = self.bounded(raw, full, 0.0)
        return replace(defaults, **values)

    def networks(self, value: Any) -> dict[str, MavlinkNetwork]:
        if not isinstance(value, list):
            raise self.error("networks", "a list of [[networks]] tables", value)
        networks: dict[str, MavlinkNetwork] = {}
        seen_urls: dict[str, str] = {}
        for n, item in enumerate(value):
            prefix = f"networks[{n}]"
            item = self.table(item, prefix)
            self.check_keys(item, NETWORK_KEYS, prefix + ".")
            name = item.get("name")
            if not isinstance(name, str) or not name.strip():
                raise self.error(prefix + ".name", "a non-empty string", name)
            if name in networks:
                raise self.error(prefix + ".name", "a name no other network has", name)
            urls = item.get("connections")
            if not isinstance(urls, list) or not urls:
                raise self.error(prefix + ".connections", "a non-empty list of URLs", urls)
            for k, url in enumerate(urls):
                self.url(url, f"{prefix}.connections[{k}]")
                if url in seen_urls:
                    raise self.error(
                        f"{prefix}.connections[{k}]",
                        f"a URL not used by network {seen_urls[url]!r}",
                        url,
                    )
                seen_urls[url] = name
            own = item.get("system_id", STATION_SYSTEM_ID)
            if isinstance(own, bool) or not isinstance(own, int) or not 1 <= own <= 255:
                raise self.error(prefix + ".system_id", "an integer in 1..255", own)
            networks[name] = MavlinkNetwork(name, tuple(urls), own)
        return networks

    def url(self, url: Any, key: str) -> str:
        problem = check_url(url)
        if problem is not None:
            raise self.error(key, problem.expected, url)
        assert isinstance(url, str)
        return url

    def vehicles(
        self,
        value: Any,
        station: StationConfig,
        declared: dict[str, MavlinkNetwork],
        origin: tuple[float, float, float] | None = None,
    ) -> tuple[tuple[VehicleConfig, ...], list[dict[str, Any]], tuple[MavlinkNetwork, ...]]:
        if not isinstance(value, list) or not value:
            raise self.error("vehicles", "at least one [[vehicles]] table", value)
        declared_urls = {u: net.name for net in declared.values() for u in net.connections}
        items = []
        # the vehicles' networks: declared ones, or implicit ones from their URLs
        for n, item in enumerate(value):
            prefix = f"vehicles[{n}]"
            if not isinstance(item, Mapping):
                raise self.error(prefix, "a table", item)
            self.check_keys(item, VEHICLE_KEYS, prefix + ".")
            if "network" in item:
                if "url" in item:
                    raise self.error(
                        prefix + ".url",
                        "no url on a vehicle that names its network (the network has them)",
                        item["url"],
                    )
                name = item["network"]
                if name not in declared:
                    known = ", ".join(repr(k) for k in declared) or "none declared"
                    raise self.error(
                        prefix + ".network", f"a [[networks]] name ({known})", name
                    )
                items.append((n, item, declared[name].name))
                continue
            url = self.url(item.get("url"), prefix + ".url")
            if url in declared_urls:
                raise self.error(
                    prefix + ".url",
                    f'network = "{declared_urls[url]}" (this URL is one of its connections)',
                    url,
                )
            items.append((n, item, DEFAULT_NETWORK if station.shared_mavsdk else url))
        implicit: dict[str, list[str]] = {}
        for _, item, net in items:
            if net not in declared and item["url"] not in implicit.setdefault(net, []):
                implicit[net].append(item["url"])
        networks = dict(declared)
        for net, urls in implicit.items():
            networks[net] = MavlinkNetwork(net, tuple(urls))
        vehicles = []
        drones = []
        seen: dict[tuple[str, int], int] = {}
        for n, item, net in items:
            prefix = f"vehicles[{n}]"
            network = networks[net]
            sysid = item.get("system_id")
            if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 255:
                raise self.error(prefix + ".system_id", "an integer in 1..255", sysid)
            if sysid == network.station_system_id:
                raise self.error(
                    prefix + ".system_id",
                    f"an id other than the station's own ({sysid}) on network {net!r}",
                    sysid,
                )
            if (net, sysid) in seen:
                fix = (
                    "give each autopilot its own MAV_SYS_ID, or put them on different "
                    "[[networks]]"
                )
                raise self.error(
                    prefix + ".system_id",
                    f"a system id unique on network {net!r} (vehicles[{seen[net, sysid]}] has "
                    f"it; {fix})",
                    sysid,
                )
            seen[net, sysid] = n
            offset = self.vector(item.get("offset", [0.0, 0.0, 0.0]), prefix + ".offset")
            hover = self.bounded(
                item.get("hover_thrust", 0.5), prefix + ".hover_thrust", 0.0, 1.0, low_open=True
            )
            if hover >= 1.0:
                raise self.error(prefix + ".hover_thrust", "a number > 0 and < 1", hover)
            url = item.get("url", network.connections[0])
            given = "start" in item
            takeoff = None if given else station.takeoff_altitude
            gps = item.get("gps", True)
            if not isinstance(gps, bool):
                raise self.error(prefix + ".gps", "true or false", gps)
            if not gps and origin is not None:
                raise self.error(
                    prefix + ".gps",
                    "true while the fleet file has an `origin` (a vehicle without GPS has no "
                    "global position: drop `origin` and give `offset`s)",
                    gps,
                )
            vehicles.append(
                VehicleConfig(url, sysid, offset, hover, network, None, takeoff, gps=gps)
            )
            drone: dict[str, Any] = {}
            if given:
                drone["start"] = item["start"]
            elif origin is not None and "goal" in item:
                # where it stands is known only once connected (its global position): the goal
                # stands in for the start (only the start-distance warning reads it)
                drone["start"] = item["goal"]
            else:
                drone["start"] = (offset + np.array([0.0, 0.0, station.takeoff_altitude])).tolist()
            for key in ("goal", "waypoints"):
                if key in item:
                    drone[key] = item[key]
            drones.append(drone)
        return tuple(vehicles), drones, tuple(networks.values())

    def origin(self, value: Any) -> tuple[float, float, float]:
        expected = "[latitude_deg, longitude_deg, altitude_m_amsl] (latitude in -90..90, " + (
            "longitude in -180..180)"
        )
        if not isinstance(value, list) or len(value) != 3:
            raise self.error("origin", expected, value)
        lat = self.bounded(value[0], "origin", -90.0, 90.0)
        lon = self.bounded(value[1], "origin", -180.0, 180.0)
        alt = self.bounded(value[2], "origin", -1000.0, 10000.0)
        return (lat, lon, alt)

    def fleet(self, data: Mapping[str, Any]) -> FleetConfig:
        if not isinstance(data, Mapping):
            raise self.error("<toml>", "a table at the top level", data)
        self.check_keys(data, TOP_KEYS, "")
        name = data.get("name", Path(self.source).stem)
        if not isinstance(name, str) or not name.strip():
            raise self.error("name", "a non-empty string", name)
        if "/" in name or any(c in name for c in "*?$#"):
            raise self.error(
                "name", "a name without '/', '*', '?', '$', '#' (a zenoh key part)", name
            )
        duration: float | None = None
        if "duration" in data:
            duration = self.bounded(data["duration"], "duration", 0.0)
            duration = duration or None
        origin = self.origin(data["origin"]) if "origin" in data else None
        station = self.station(data.get("station", {}))
        declared = self.networks(data.get("networks", []))
        vehicles, drones, networks = self.vehicles(
            data.get("vehicles"), station, declared, origin
        )
        if origin is not None:
            vehicles = tuple(replace(v, origin=origin) for v in vehicles)
        scenario_doc: dict[str, Any] = {
            "name": name,
            "description": data.get("description", ""),
            "duration": duration or 1.0,
            "drones": drones,
        }
        for key in ("goal_tolerance", "waypoint_period", "planner", "graph"):
            if key in data:
                scenario_doc[key] = data[key]
        # The vehicles' failsafe braking for the certificate: none modelled unless the fleet
        # file says (real autopilots' envelopes are their own, not the simulator's).
        scenario_doc["failsafe"] = data.get("failsafe", {"kind": "none"})
        try:
            scenario = parse_scenario(scenario_doc, source=self.source)
        except ScenarioError as e:
            key = e.key.replace("drones", "vehicles", 1) if e.key.startswith("drones") else e.key
            raise FleetConfigError(self.source, key, e.expected, e.got) from e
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
            station=station,
            scenario=scenario,
            duration=duration,
            source=self.source,
            networks=networks,
            origin=origin,
        )
