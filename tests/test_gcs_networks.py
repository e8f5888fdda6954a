"""Two vehicles answering to one system id on two MAVLink networks are two vehicles (they were
merged into one MAVSDK system: both flown by one stream, 0.08 m apart)."""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from gcs.cli.serve import serve
from gcs.config.fleet import parse_fleet_config
from gcs.ports import free_udp_ports
from gcs.vehicles.sessions import MavsdkSessions

pytestmark = pytest.mark.timeout(120)


def test_one_mavsdk_instance_per_network() -> None:
    config = parse_fleet_config(
        {
            "networks": [
                {"name": "a", "connections": ["udpin://127.0.0.1:14600"]},
                {"name": "b", "connections": ["udpin://127.0.0.1:14601"], "system_id": 200},
            ],
            "vehicles": [
                {"network": "a", "system_id": 1, "goal": [0, 0, 2]},
                {"network": "b", "system_id": 1, "goal": [0, 2, 2]},
            ],
        }
    )
    sessions = MavsdkSessions(config.station)
    hubs = [sessions.hub_of(v) for v in config.vehicles]
    assert hubs[0] is not hubs[1] and set(sessions.hubs) == {"a", "b"}
    assert hubs[1] is not None and hubs[1].station_system_id == 200
    assert hubs[1].connections == ("udpin://127.0.0.1:14601",)


async def test_two_vehicles_with_system_id_1_on_two_networks_fly_apart() -> None:
    from sim.fleet import SimFleet, Spawn

    base = free_udp_ports(2)
    config = parse_fleet_config(
        {
            "name": "twoids",
            "station": {"zenoh": False},
            "networks": [
                {"name": "left", "connections": [f"udpin://127.0.0.1:{base}"]},
                {"name": "right", "connections": [f"udpin://127.0.0.1:{base + 1}"]},
            ],
            "vehicles": [
                {"network": "left", "system_id": 1, "start": [0, 0, 1], "goal": [0.5, 0, 1]},
                {"network": "right", "system_id": 1, "offset": [0, 1.0, 0],
                 "start": [0, 1, 1], "goal": [-0.5, 1, 1]},
            ],
        },
        "twoids.toml",
    )  # fmt: skip
    # two one-vehicle simulators: both vehicles have system id 1
    left = SimFleet([Spawn((0.0, 0.0, -1.0))], base_port=base)
    right = SimFleet([Spawn((0.0, 0.0, -1.0))], base_port=base + 1)
    async with left, right:
        station = await serve(config, duration=4.0)
        await asyncio.sleep(0.2)
        truth = [left.truth(0), right.truth(0)]
    assert station.log.lost == [] and station.log.failsafes == []
    assert truth[0].position_ned[0] > 0.3 and truth[1].position_ned[0] < -0.3  # each its own way
    assert all(t.mode == "HOLD" for t in truth)
    assert np.linalg.norm(np.subtract(truth[0].position_ned, truth[1].position_ned)) > 0.5
