"""`swarm-gcs serve`: landed vehicles take off and fly, a goal changes over zenoh, they hold."""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import sys
from pathlib import Path

import numpy as np
import pytest

from gcs.cli.serve import serve
from gcs.config.fleet import parse_fleet_config
from gcs.console.settings import ConsoleSettings
from gcs.ports import free_udp_ports

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.timeout(120)


async def test_serve_takes_off_flies_changes_goal_and_holds(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """... and its operator console (`--console`) answers with its token and holds vehicle 0."""
    import aiohttp
    import zenoh

    from sim.fleet import SimFleet, Spawn

    base = free_udp_ports(2)
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        zport = probe.getsockname()[1]
    config = parse_fleet_config(
        {
            "name": "test",
            "station": {"zenoh_listen": f"tcp/127.0.0.1:{zport}", "takeoff_altitude": 1.5},
            "vehicles": [
                {
                    "url": f"udpin://127.0.0.1:{base}",
                    "system_id": 1,
                    "start": [0.0, 0.0, 1.5],
                    "goal": [0.5, 0.0, 1.5],
                },
                {
                    "url": f"udpin://127.0.0.1:{base + 1}",
                    "system_id": 2,
                    "start": [0.0, 1.0, 1.5],
                    "goal": [0.5, 1.0, 1.5],
                },
            ],
        },
        "test.toml",
    )
    spawns = [Spawn((0.0, 0.0, 0.0), airborne=False), Spawn((0.0, 1.0, 0.0), airborne=False)]
    new_goal = [-0.5, 1.5, 2.0]
    async with SimFleet(spawns, base_port=base) as fleet:
        stop = asyncio.Event()

        async def operator() -> None:
            cfg = zenoh.Config()
            cfg.insert_json5("scouting/multicast/enabled", "false")
            cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zport}"]))
            session = zenoh.open(cfg)
            try:
                for _ in range(400):  # bounded: wait until flying (offboard), at most 40 s
                    if fleet.truth(1).mode == "OFFBOARD":
                        break
                    await asyncio.sleep(0.1)
                for _ in range(5):
                    session.put("swarm-gcs/test/goal/1", json.dumps(new_goal))
                    await asyncio.sleep(0.2)
            finally:
                session.close()
            url = next(line.split(" ", 1)[1] for line in capsys.readouterr().out.splitlines()
                       if line.startswith("console: "))  # fmt: skip
            base_url, token = url.split("/?token=")
            auth = {"Authorization": f"Bearer {token}"}
            async with aiohttp.ClientSession() as http:
                async with http.get(base_url + "/api/state", headers=auth) as r:
                    state = await r.json()
                    assert r.status == 200 and state["state"] == "flying"
                    assert [v["state"] for v in state["vehicles"]] == ["offboard"] * 2
                hold = {"command": "hold", "vehicles": [0]}
                async with http.post(base_url + "/api/command", json=hold, headers=auth) as r:
                    answer = await r.json()
                    assert r.status == 200, answer
                    assert answer["outcomes"] == [{"vehicle": 0, "ok": True, "detail": "hold"}]
            await asyncio.sleep(6.0)
            stop.set()  # what SIGINT / SIGTERM do

        task = asyncio.create_task(operator())
        station = await serve(config, stop=stop, console=ConsoleSettings("127.0.0.1", 0))
        await task
        await asyncio.sleep(0.3)
        truth = [fleet.truth(i) for i in range(2)]
    assert np.allclose(station.mission.goal(1), new_goal)
    assert [c[1:3] for c in station.log.operator_commands] == [("hold", 0)]
    assert station.log.lost == [] and station.log.failsafes == []
    assert station.log.replans >= 5
    for state in truth:
        assert state.armed and state.mode == "HOLD"  # held at the end, not fought, not landed
        assert -state.position_ned[2] > 1.0  # took off
    # vehicle 1 went towards the goal sent over zenoh
    assert truth[1].position_ned[1] > 1.2 and -truth[1].position_ned[2] > 1.6


async def test_serve_ends_cleanly_on_sigterm(tmp_path: Path) -> None:
    from sim.fleet import SimFleet, Spawn

    base = free_udp_ports(1)
    fleet_file = tmp_path / "fleet.toml"
    fleet_file.write_text(
        'name = "sigterm"\n[station]\nzenoh = false\n'
        f'[[vehicles]]\nurl = "udpin://127.0.0.1:{base}"\nsystem_id = 1\n'
        "start = [0.0, 0.0, 1.0]\ngoal = [0.5, 0.0, 1.0]\n"
    )
    async with SimFleet([Spawn((0.0, 0.0, -1.0))], base_port=base) as fleet:
        proc = await asyncio.create_subprocess_exec(
            sys.executable,
            "-m",
            "gcs.cli",
            "serve",
            str(fleet_file),
            cwd=ROOT,
            stderr=asyncio.subprocess.PIPE,
            stdout=asyncio.subprocess.DEVNULL,
        )
        try:
            for _ in range(300):  # bounded: until it flies the vehicle, at most 30 s
                if fleet.truth(0).mode == "OFFBOARD":
                    break
                await asyncio.sleep(0.1)
            assert fleet.truth(0).mode == "OFFBOARD"
            await asyncio.sleep(1.0)
            proc.send_signal(signal.SIGTERM)
            _, err = await asyncio.wait_for(proc.communicate(), 20.0)
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
        await asyncio.sleep(0.3)
        state = fleet.truth(0)
    assert proc.returncode == 0
    assert state.mode == "HOLD" and state.armed
    lines = [json.loads(line) for line in err.decode().splitlines() if line.startswith("{")]
    messages = [entry["msg"] for entry in lines]
    assert any("SIGTERM received" in m for m in messages)
    assert any(m.startswith("done:") for m in messages)
    assert {"ts", "level", "logger", "msg"} <= set(lines[0])
