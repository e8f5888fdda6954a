"""Onboard execution's access control on a real zenoh router (gcs/onboard/access.py): each
companion's credentials put only its own drone's keys, the station's only the mission and goal
changes; a spoofed put goes nowhere, an intruder is refused at the handshake."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.onboard.access import STATION_USER, drone_user, fleet_access_control
from gcs.onboard.messages import DroneReport, MissionOrder, encode_order, encode_report
from gcs.onboard.onboard_planner import OnboardPlanner
from gcs.onboard.supervisor import Supervisor
from gcs.ports import free_tcp_port
from planner.exceptions import TransportError
from planner.protocol.zenoh_transport import (
    admm_key,
    alive_key,
    mission_key,
    open_session,
    state_key,
)
from planner.scenarios.scenario import load_scenario

FLEET = "lab"
ROOT = Path(__file__).resolve().parents[1]
PASSWORDS = {"router": "r0", STATION_USER: "s0", drone_user(0): "d0", drone_user(1): "d1"}


def report(drone: int) -> DroneReport:
    return DroneReport(drone, 4, 1.8, np.zeros(3), np.zeros(3), np.ones(3), True, "offboard")


def wait_until(predicate: Any, timeout: float = 10.0) -> None:
    for _ in range(int(timeout / 0.02)):
        if predicate():
            return
        time.sleep(0.02)
    raise AssertionError("timed out")


@pytest.fixture
def router(tmp_path: Path) -> Any:
    users = tmp_path / "users.txt"
    users.write_text("".join(f"{u}:{p}\n" for u, p in PASSWORDS.items()))
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    session = open_session(None, {
        "mode": "router", "listen/endpoints": [endpoint],
        "transport/auth/usrpwd/user": "router", "transport/auth/usrpwd/password": "r0",
        "transport/auth/usrpwd/dictionary_file": str(users),
        "access_control": fleet_access_control(FLEET, 2),
    })
    yield endpoint
    session.close()


def client(endpoint: str, user: str, password: str | None = None) -> Any:
    return open_session(None, {
        "mode": "client", "connect/endpoints": [endpoint],
        "transport/auth/usrpwd/user": user,
        "transport/auth/usrpwd/password": PASSWORDS[user] if password is None else password,
    })


def test_each_credential_puts_only_its_own_keys(router: str) -> None:
    scenario = load_scenario(ROOT / "config" / "scenarios" / "seed_custom.toml")
    station, drone0, drone1 = (client(router, u) for u in
                               (STATION_USER, drone_user(0), drone_user(1)))
    supervisor = Supervisor(station, FLEET, 5)
    planner = OnboardPlanner(drone1, FLEET, 1, scenario, scenario.planner, 0.8, 1.5, 1.0)
    seen: list[str] = []
    spy = drone1.declare_subscriber(f"swarm-gcs/{FLEET}/**", lambda s: seen.append(
        str(s.key_expr)))
    token = drone0.liveliness().declare_token(alive_key(FLEET, 0))
    try:
        time.sleep(0.5)
        drone0.put(state_key(FLEET, 0), encode_report(report(0), FLEET))  # its own: delivered
        wait_until(lambda: 0 in supervisor.reports() and 0 in planner.heard())
        wait_until(lambda: 0 in planner._alive)  # its liveliness token, with history
        # drone 0's credentials cannot speak for drone 1, nor for the station
        drone0.put(state_key(FLEET, 1), encode_report(report(1), FLEET))
        drone0.put(admm_key(FLEET, 1, "final", [0]), b"x")
        drone0.put(mission_key(FLEET), encode_order(MissionOrder(1.0, "land"), FLEET))
        spoofed = drone0.liveliness().declare_token(alive_key(FLEET, 1))
        # the station's own keys, from the station: delivered
        station.put(mission_key(FLEET), encode_order(MissionOrder(1.0, "hold"), FLEET))
        wait_until(lambda: mission_key(FLEET) in seen)
        time.sleep(0.5)
        assert 1 not in supervisor.reports() and 1 not in planner._alive
        assert seen.count(mission_key(FLEET)) == 1  # the station's, not drone 0's
        assert admm_key(FLEET, 1, "final", [0]) not in seen
        spoofed.undeclare()
    finally:
        token.undeclare()
        spy.undeclare()
        planner.close_blocking()
        asyncio.run(supervisor.close())
        for s in (station, drone0, drone1):
            s.close()


def test_an_intruder_is_refused(router: str) -> None:
    with pytest.raises(TransportError, match="could not open"):
        client(router, drone_user(0), "wrong")
