"""FLEET.toml: the real fleet the daemon (`swarm-gcs serve`) flies.

    name = "lab"                      # used in logs and in the zenoh key prefix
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
    deadline_fraction = 0.8           # a replan must finish within this * replan_period
    takeoff_altitude = 2.0            # [m] default start height above a landed vehicle's origin
    land_at_end = false               # at the end: land (true) or hold (false)
    zenoh = true                      # listen for goal changes on zenoh (see gcs.remote)
    zenoh_listen = "tcp/127.0.0.1:7447"   # zenoh endpoint to listen on ("" = zenoh defaults)
    shared_mavsdk = true              # one MAVSDK instance for all vehicles (else one each)
    planner_process = true            # plan in a worker process (else in a thread)
    planners = "inprocess"            # "inprocess" (as planner_process says), "processes" (one
                                      # agent process per drone here) or "zenoh" (external
                                      # `swarm-gcs agent`s; the station waits for them)
    planners_zenoh = ""               # zenoh JSON5 for the agents' session ("" = a router on
                                      # planners_listen, multicast scouting off)
    planners_listen = "tcp/127.0.0.1:7448"  # where that router listens

    [planner]                         # as in scenarios (planner.config.PlannerConfig)
    [graph]                           # as in scenarios

    [[vehicles]]
    url = "udpin://0.0.0.0:14540"     # MAVSDK connection URL
    system_id = 1                     # MAVLink system id of the autopilot
    offset = [0.0, 0.0, 0.0]          # [m] its local NED origin in the fleet frame (x N, y E, z up)
    hover_thrust = 0.5                # normalised thrust that holds altitude
    start = [0.0, 0.0, 2.0]           # [m] optional, fleet frame: where a landed vehicle takes off
                                      # to (default offset + [0, 0, takeoff_altitude])
    goal = [1.0, 0.0, 2.0]            # [m] fleet frame
    waypoints = [[0.5, 0.5, 2.0]]     # optional, visited before goal

Every mistake raises `FleetConfigError(path, key, expected, got)` before any vehicle is touched;
the planner, graph and drone keys are validated by `planner.scenario.parse_scenario` and its
errors reported against the fleet file's keys (drones[i] -> vehicles[i]).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.exceptions import FleetConfigError
from planner.exceptions import ScenarioError
from planner.scenario import Scenario, parse_scenario
from planner.toml_tables import TableParser, read_toml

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
)
VEHICLE_KEYS = ("url", "system_id", "offset", "hover_thrust", "start", "goal", "waypoints")
URL_SCHEMES = ("udpin://", "udpout://", "udp://", "tcpin://", "tcpout://", "tcp://", "serial://")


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
        deadline_fraction: A replan must be done within this fraction of replan_period.
        takeoff_altitude: Default start height above a landed vehicle's origin [m].
        land_at_end: Land at the end of the flight (else hold).
        zenoh: Listen for goal changes on zenoh (serve only).
        zenoh_listen: Zenoh endpoint the daemon listens on, e.g. "tcp/127.0.0.1:7447"
            ("" = zenoh's defaults).
        shared_mavsdk: One MAVSDK instance for every vehicle (cheaper, see gcs.link.MavsdkHub)
            rather than one per vehicle.
        planner_process: Run the planner in a worker process (its own GIL and core, see
            gcs.planner_process) rather than a thread of the station's process.
        tracking_margin: Distance [m] the planner keeps (and certifies) on top of
            min_separation, for the vehicles' tracking error.
        planners: Where the agents run: "inprocess" (one FleetPlanner, in a worker process as
            `planner_process` says), "processes" (one `swarm-gcs agent` process per drone on
            loopback, started and stopped by the station) or "zenoh" (external agents over
            zenoh: the station waits for their liveliness tokens, gcs/zenoh_planner.py).
        planners_zenoh: Path of the zenoh JSON5 config of the station's planner session
            ("" = a router listening on `planners_listen`, multicast scouting off).
        planners_listen: Endpoint of that router, e.g. "tcp/0.0.0.0:7448".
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
    deadline_fraction: float = 0.8
    takeoff_altitude: float = 2.0
    land_at_end: bool = False
    zenoh: bool = True
    zenoh_listen: str = ""
    shared_mavsdk: bool = True
    planner_process: bool = True
    tracking_margin: float = 0.05
    planners: str = "inprocess"
    planners_zenoh: str = ""
    planners_listen: str = "tcp/127.0.0.1:7448"


PLANNERS = ("inprocess", "processes", "zenoh")
"""Where the planner agents run (`StationConfig.planners`)."""

STATION_KEYS = tuple(f.name for f in fields(StationConfig))


@dataclass(frozen=True)
class VehicleConfig:
    """One vehicle of the fleet.

    Attributes:
        url: MAVSDK connection URL, e.g. "udpin://127.0.0.1:14540".
        system_id: MAVLink system id of its autopilot (1..255).
        offset: Its local NED origin in the fleet frame, shape (3,) [m].
        hover_thrust: Normalised thrust in (0, 1) that holds altitude.
    """

    url: str
    system_id: int
    offset: Array = field(default_factory=lambda: np.zeros(3))
    hover_thrust: float = 0.5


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
    """

    name: str
    vehicles: tuple[VehicleConfig, ...]
    station: StationConfig
    scenario: Scenario
    duration: float | None
    source: str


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
            "setpoint_rate",
            "max_acc",
            "lost_timeout",
            "connect_timeout",
            "takeoff_altitude",
        }
        for key, raw in value.items():
            full = "station." + key
            default = getattr(defaults, key)
            if key == "planners":
                if raw not in PLANNERS:
                    raise self.error(full, " or ".join(f'"{p}"' for p in PLANNERS), raw)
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
            elif key in positive:
                values[key] = self.bounded(raw, full, 0.0, low_open=True)
            else:
                values[key] = self.bounded(raw, full, 0.0)
        return replace(defaults, **values)

    def vehicles(
        self, value: Any, station: StationConfig
    ) -> tuple[tuple[VehicleConfig, ...], list[dict[str, Any]]]:
        if not isinstance(value, list) or not value:
            raise self.error("vehicles", "at least one [[vehicles]] table", value)
        vehicles = []
        drones = []
        seen_urls: dict[str, int] = {}
        seen_ids: dict[int, int] = {}
        for n, item in enumerate(value):
            prefix = f"vehicles[{n}]"
            if not isinstance(item, Mapping):
                raise self.error(prefix, "a table", item)
            self.check_keys(item, VEHICLE_KEYS, prefix + ".")
            url = item.get("url")
            if not isinstance(url, str) or not url.startswith(URL_SCHEMES):
                raise self.error(
                    prefix + ".url",
                    'a MAVSDK connection URL such as "udpin://0.0.0.0:14540" (schemes: '
                    + ", ".join(URL_SCHEMES)
                    + ")",
                    url,
                )
            if url in seen_urls:
                raise self.error(
                    prefix + ".url", f"a URL not used by vehicles[{seen_urls[url]}]", url
                )
            seen_urls[url] = n
            sysid = item.get("system_id")
            if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 255:
                raise self.error(prefix + ".system_id", "an integer in 1..255", sysid)
            if sysid in seen_ids and url == value[seen_ids[sysid]].get("url"):
                raise self.error(prefix + ".system_id", "a system id unique on its link", sysid)
            seen_ids[sysid] = n
            offset = self.vector(item.get("offset", [0.0, 0.0, 0.0]), prefix + ".offset")
            hover = self.bounded(
                item.get("hover_thrust", 0.5), prefix + ".hover_thrust", 0.0, 1.0, low_open=True
            )
            if hover >= 1.0:
                raise self.error(prefix + ".hover_thrust", "a number > 0 and < 1", hover)
            vehicles.append(VehicleConfig(url, sysid, offset, hover))
            drone: dict[str, Any] = {}
            if "start" in item:
                drone["start"] = item["start"]
            else:
                drone["start"] = (offset + np.array([0.0, 0.0, station.takeoff_altitude])).tolist()
            for key in ("goal", "waypoints"):
                if key in item:
                    drone[key] = item[key]
            drones.append(drone)
        return tuple(vehicles), drones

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
        station = self.station(data.get("station", {}))
        vehicles, drones = self.vehicles(data.get("vehicles"), station)
        scenario_doc: dict[str, Any] = {
            "name": name,
            "description": data.get("description", ""),
            "duration": duration or 1.0,
            "drones": drones,
        }
        for key in ("goal_tolerance", "waypoint_period", "planner", "graph"):
            if key in data:
                scenario_doc[key] = data[key]
        try:
            scenario = parse_scenario(scenario_doc, source=self.source)
        except ScenarioError as e:
            key = e.key.replace("drones", "vehicles", 1) if e.key.startswith("drones") else e.key
            raise FleetConfigError(self.source, key, e.expected, e.got) from e
        return FleetConfig(
            name=name,
            vehicles=vehicles,
            station=station,
            scenario=scenario,
            duration=duration,
            source=self.source,
        )
