"""FLEET.toml validation: every mistake names the file, the key and what was expected."""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.config.fleet import load_fleet_config, parse_fleet_config
from gcs.exceptions import FleetConfigError

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "config" / "fleet.example.toml"


def example() -> dict[str, Any]:
    return tomllib.loads(EXAMPLE.read_text())


def test_the_example_loads() -> None:
    fleet = load_fleet_config(EXAMPLE)
    assert fleet.name == "loopback"
    assert [v.url for v in fleet.vehicles] == [f"udpin://127.0.0.1:{14540 + i}" for i in range(5)]
    assert [v.system_id for v in fleet.vehicles] == [1, 2, 3, 4, 5]
    assert fleet.scenario.size == 5
    assert fleet.scenario.drones[0].waypoints.shape == (1, 3)
    assert fleet.station.setpoint_rate == 50.0 and fleet.station.lost_timeout == 1.5
    assert fleet.duration is None


def test_defaults_start_above_the_offset() -> None:
    data = {
        "vehicles": [
            {"url": "udpin://0.0.0.0:14540", "system_id": 1, "offset": [1, 2, 0], "goal": [0, 0, 2]}
        ],
        "station": {"takeoff_altitude": 3.0},
    }
    fleet = parse_fleet_config(data, "f.toml")
    assert np.allclose(fleet.scenario.starts(), [[1, 2, 3]])
    assert fleet.name == "f"


def edit(path: str, value: Any) -> dict[str, Any]:
    """The example with one key set (value None: deleted); path like 'vehicles.2.url'."""
    data = copy.deepcopy(example())
    *parents, last = path.split(".")
    target: Any = data
    for part in parents:
        target = target[int(part)] if part.isdigit() else target[part]
    if value is None:
        del target[int(last) if last.isdigit() else last]
    else:
        target[int(last) if last.isdigit() else last] = value
    return data


@pytest.mark.parametrize(
    ("path", "value", "key", "expected"),
    [
        ("vehicles.2.url", "http://x", "vehicles[2].url", "a MAVSDK connection URL"),
        ("vehicles.1.system_id", 1, "vehicles[1].system_id", "a system id unique on network"),
        ("vehicles.1.system_id", 245, "vehicles[1].system_id", "other than the station's own"),
        ("vehicles.2.url", "udpin://127.0.0.1:99999", "vehicles[2].url", "a port in 1..65535"),
        ("vehicles.2.url", "udp://:14540", "vehicles[2].url", "udpin:// (listen)"),
        ("vehicles.2.url", "udpin://no-such-host.invalid:14540", "vehicles[2].url", "resolves"),
        ("vehicles.2.url", "udpin://14540", "vehicles[2].url", "HOST:PORT"),
        ("station.kp", 0, "station.kp", "> 0"),
        ("station.kd", 0.0, "station.kd", "> 0"),
        ("planner.replan_period", 0.001, "planner.replan_period", "a period >= 0.05 s"),
        ("origin", [91.0, 8.5, 488.0], "origin", "<= 90"),
        ("origin", [47.0, 8.5], "origin", "[latitude_deg, longitude_deg, altitude_m_amsl]"),
        ("vehicles.0.system_id", 0, "vehicles[0].system_id", "an integer in 1..255"),
        ("vehicles.0.system_id", None, "vehicles[0].system_id", "an integer in 1..255"),
        ("vehicles.3.offset", [0, 0], "vehicles[3].offset", "a list of 3 finite numbers"),
        ("vehicles.4.hover_thrust", 1.2, "vehicles[4].hover_thrust", "> 0 and < 1"),
        ("vehicles.1.goal", [0, "a", 0], "vehicles[1].goal", "a list of 3 finite numbers"),
        ("vehicles.1.colour", "red", "vehicles[1].colour", "a known key"),
        ("station.setpoint_rate", 0, "station.setpoint_rate", "> 2"),
        ("station.land_at_end", 1, "station.land_at_end", "true or false"),
        ("station.deadline_fraction", 1.5, "station.deadline_fraction", "<= 1"),
        ("station.zenoh_listen", "7447", "station.zenoh_listen", "a zenoh endpoint"),
        ("station.speed", 3, "station.speed", "a known key"),
        ("station.planners", "cloud", "station.planners", '"inprocess" | "processes"'),
        ("station.planners_zenoh", 3, "station.planners_zenoh", "a zenoh JSON5 file"),
        ("station.gps_correction", "on", "station.gps_correction", '"off" | "altitude" |'),
        ("station.gps_correction", True, "station.gps_correction", '"position"'),
        ("station.gps_altitude_correction", True, "station.gps_altitude_correction",
         "did you mean 'station.gps_correction'"),
        ("station.planners_listen", "7448", "station.planners_listen", "a zenoh endpoint"),
        ("station.streamer", "thread", "station.streamer", '"process" | "inprocess"'),
        ("station.tracking_lead", 0.8, "station.tracking_lead", "<= 0.5"),
        ("station.tracking_lead", -0.1, "station.tracking_lead", ">= 0"),
        ("station.widen_tracking_margin", "yes", "station.widen_tracking_margin",
         "true or false"),
        ("station.resume_after_failsafe", "yes", "station.resume_after_failsafe",
         "true or false"),
        ("planner.horizon", "30", "planner.horizon", "an integer"),
        ("planner.dt", -0.1, "planner", "settings that work together"),
        ("graph.kind", "star", "graph.kind", '"complete"'),
        ("vehicles", [], "vehicles", "at least one [[vehicles]] table"),
        ("name", "a/b", "name", "a name without '/'"),
        ("altitude", 3, "altitude", "a known key"),
    ],
)
def test_errors_name_file_key_and_expectation(
    path: str, value: Any, key: str, expected: str
) -> None:
    with pytest.raises(FleetConfigError) as info:
        parse_fleet_config(edit(path, value), "fleet.toml")
    error = info.value
    assert error.path == "fleet.toml"
    assert error.key == key
    assert expected in error.expected
    assert str(error).startswith(f"fleet.toml: {key}: expected ")


def test_unreadable_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(FleetConfigError, match="<file>: expected a readable UTF-8 TOML file"):
        load_fleet_config(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[[vehicles]\nurl = 1\n")
    with pytest.raises(FleetConfigError, match="bad.toml: <toml>: expected valid TOML"):
        load_fleet_config(bad)


def test_exact_message() -> None:
    with pytest.raises(FleetConfigError) as info:
        parse_fleet_config(edit("vehicles.0.system_id", 300), "lab.toml")
    assert (
        str(info.value) == "lab.toml: vehicles[0].system_id: expected an integer in 1..255, got 300"
    )


def test_two_vehicles_with_one_system_id_on_two_urls_are_not_merged() -> None:
    """Today's fleet files: URLs share one MAVSDK instance, so one id twice is an error..."""
    data = edit("vehicles.1.system_id", 1)
    with pytest.raises(FleetConfigError) as info:
        parse_fleet_config(data, "f.toml")
    assert info.value.key == "vehicles[1].system_id"
    assert "vehicles[0] has it" in info.value.expected and "MAV_SYS_ID" in info.value.expected
    # ... unless each URL is its own network (one MAVSDK instance each)
    data["station"]["shared_mavsdk"] = False
    fleet = parse_fleet_config(data, "f.toml")
    assert [v.network.name for v in fleet.vehicles if v.network][:2] == [
        "udpin://127.0.0.1:14540",
        "udpin://127.0.0.1:14541",
    ]


def test_networks_are_system_id_namespaces() -> None:
    data = example()
    data["networks"] = [
        {"name": "a", "connections": ["udpin://0.0.0.0:14540"]},
        {"name": "b", "connections": ["udpin://0.0.0.0:14541"], "system_id": 200},
    ]
    for n, vehicle in enumerate(data["vehicles"]):
        del vehicle["url"]
        vehicle["network"] = "a" if n < 3 else "b"
        vehicle["system_id"] = 1 + n % 3
    fleet = parse_fleet_config(data, "f.toml")
    assert [v.label for v in fleet.vehicles] == ["a/1", "a/2", "a/3", "b/1", "b/2"]
    assert [(n.name, n.station_system_id) for n in fleet.networks] == [("a", 245), ("b", 200)]
    data["vehicles"][4]["system_id"] = 1
    with pytest.raises(FleetConfigError, match=r"vehicles\[4\].system_id: .*unique on network 'b'"):
        parse_fleet_config(data, "f.toml")
    data["vehicles"][4]["network"] = "c"
    with pytest.raises(FleetConfigError, match=r"vehicles\[4\].network: expected a \[\[networks"):
        parse_fleet_config(data, "f.toml")
    data["networks"][1]["connections"] = ["udpout://127.0.0.1:0"]
    with pytest.raises(FleetConfigError, match=r"networks\[1\].connections\[0\]: .*1..65535"):
        parse_fleet_config(data, "f.toml")


def test_an_origin_puts_every_vehicle_in_the_global_frame() -> None:
    data = example()
    data["origin"] = [47.397742, 8.545594, 488.0]
    fleet = parse_fleet_config(data, "f.toml")
    assert fleet.origin == (47.397742, 8.545594, 488.0)
    assert all(v.origin == fleet.origin for v in fleet.vehicles)
    assert parse_fleet_config(example(), "f.toml").vehicles[0].origin is None
