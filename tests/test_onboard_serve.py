"""`swarm-gcs onboard` and `swarm-gcs serve` with `[station] execution = "onboard"`, as they are
deployed: a zenoh router, one companion process per vehicle, the station in a process of its
own. The station is killed (SIGKILL) mid-crossing: the companions fly on; a restarted station
re-attaches to the flight and reports it; its SIGTERM holds the fleet.

The vehicles are simulated in this process (sim.fleet, landed at the start: the companions
take them off); the separation is checked on the simulator's truth rows.
"""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from gcs.ports import free_udp_ports

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.timeout(180)

MIN_SEPARATION = 0.4


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


async def start(*args: str, log: Path) -> asyncio.subprocess.Process:
    return await asyncio.create_subprocess_exec(
        sys.executable, "-m", "gcs.cli", *args, cwd=ROOT, stdin=asyncio.subprocess.DEVNULL,
        stdout=asyncio.subprocess.DEVNULL, stderr=log.open("ab"))


async def stop(proc: asyncio.subprocess.Process, sig: int = signal.SIGTERM) -> int:
    if proc.returncode is None:
        proc.send_signal(sig)
        try:
            await asyncio.wait_for(proc.wait(), 20.0)
        except TimeoutError:
            proc.kill()
            await proc.wait()
    return int(proc.returncode or 0)


def messages(log: Path) -> list[str]:
    return [json.loads(line)["msg"] for line in log.read_text().splitlines()
            if line.startswith("{")]


async def until(predicate, timeout: float, what: str) -> None:
    for _ in range(int(timeout / 0.1)):  # bounded
        if predicate():
            return
        await asyncio.sleep(0.1)
    raise AssertionError(f"not within {timeout} s: {what}")


async def test_a_station_killed_mid_crossing_the_fleet_flies_on_a_new_one_reattaches(
    tmp_path: Path,
) -> None:
    from sim.fleet import SimFleet, Spawn

    base = free_udp_ports(2)
    router = f"tcp/127.0.0.1:{free_tcp_port()}"
    goals = np.array([[2.0, 0.0, 1.5], [0.0, 0.0, 1.5]])
    fleet_file = tmp_path / "fleet.toml"
    fleet_file.write_text(
        'name = "onboard"\n'
        f'[station]\nexecution = "onboard"\nzenoh_connect = "{router}"\nzenoh = false\n'
        'streamer = "inprocess"\n'
        f'[[vehicles]]\nurl = "udpin://127.0.0.1:{base}"\nsystem_id = 1\n'
        f"start = [0.0, 0.0, 1.5]\ngoal = {goals[0].tolist()}\n"
        f'[[vehicles]]\nurl = "udpin://127.0.0.1:{base + 1}"\nsystem_id = 2\n'
        f"start = [2.0, 0.0, 1.5]\ngoal = {goals[1].tolist()}\n"
    )
    spawns = [Spawn((0.0, 0.0, 0.0), airborne=False), Spawn((2.0, 0.0, 0.0), airborne=False)]
    procs: list[asyncio.subprocess.Process] = []
    async with SimFleet(spawns, base_port=base, truth_memory=None) as fleet:
        try:
            procs.append(await start("router", "--listen", router, log=tmp_path / "router.log"))
            await asyncio.sleep(0.5)
            companions = [await start("onboard", str(fleet_file), "--drone", str(i),
                                      "--connect", router, log=tmp_path / f"companion{i}.log")
                          for i in range(2)]
            procs += companions
            station = await start("serve", str(fleet_file), log=tmp_path / "serve1.log")
            procs.append(station)
            await until(lambda: all(fleet.truth(i).mode == "OFFBOARD" for i in range(2)), 90.0,
                        "both vehicles flown by their companions")
            await asyncio.sleep(1.5)
            assert await stop(station, signal.SIGKILL) == -signal.SIGKILL
            await asyncio.sleep(3.0)
            # flying on, by themselves
            assert all(fleet.truth(i).mode == "OFFBOARD" for i in range(2))
            again = await start("serve", str(fleet_file), log=tmp_path / "serve2.log")
            procs.append(again)
            await until(lambda: any("attached to the flight" in m
                                    for m in messages(tmp_path / "serve2.log")), 20.0,
                        "the restarted station re-attached")

            def arrived() -> bool:
                p = np.array([fleet.truth(i).position_ned for i in range(2)]) * [1, 1, -1]
                return bool((np.linalg.norm(p - goals, axis=1) < 0.1).all())

            await until(arrived, 40.0, "both goals reached")
            assert await stop(again) == 0
            await until(lambda: all(fleet.truth(i).mode == "HOLD" for i in range(2)), 10.0,
                        "both vehicles held at the station's order")
            codes = [await stop(c) for c in companions]
        finally:
            for proc in procs:
                await stop(proc, signal.SIGKILL)
        rows = list(fleet.truth_rows)
    assert codes == [0, 0]
    by_time: dict[float, dict[int, tuple[float, float, float]]] = {}
    for row in rows:
        by_time.setdefault(row[0], {})[row[1]] = (row[2], row[3], row[4])
    samples = [np.array([g[1], g[2]]) for g in by_time.values() if len(g) == 2]
    assert len(samples) > 500
    assert min(float(pdist(s)[0]) for s in samples) >= MIN_SEPARATION
    log2 = messages(tmp_path / "serve2.log")
    assert any(m.startswith("t=") and "0: flying/offboard" in m for m in log2), log2[-5:]
    for i in range(2):
        assert any("the station is gone" in m for m in messages(tmp_path / f"companion{i}.log"))
