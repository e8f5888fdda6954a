"""`swarm-gcs serve` whose planner worker is SIGKILLed: restarted, and once it cannot be any
more, the fleet holds and serve exits 1 (it logged "replan failed" every second and exited 0)."""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
from pathlib import Path

import pytest

from gcs.planning.planner_process import RESTARTS
from gcs.ports import free_udp_ports
from gcs.streaming.child import PROCESS_NAME

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.timeout(150)


def planner_workers(parent: int) -> list[int]:
    """The spawned multiprocessing children of `parent` (not its resource tracker, nor its
    setpoint streamer process)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
            comm = (entry / "comm").read_text().strip()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == parent and "spawn_main" in cmdline and comm != PROCESS_NAME:
            found.append(int(entry.name))
    return found


async def test_a_killed_planner_is_restarted_then_the_fleet_holds_and_serve_exits_1(
    tmp_path: Path,
) -> None:
    from sim.fleet import SimFleet, Spawn

    base = free_udp_ports(1)
    fleet_file = tmp_path / "fleet.toml"
    fleet_file.write_text(
        'name = "killed"\n[station]\nzenoh = false\n'
        f'[[vehicles]]\nurl = "udpin://127.0.0.1:{base}"\nsystem_id = 1\n'
        "start = [0.0, 0.0, 1.0]\ngoal = [0.5, 0.0, 1.0]\n"
    )
    async with SimFleet([Spawn((0.0, 0.0, -1.0))], base_port=base) as fleet:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "gcs.cli", "serve", str(fleet_file),
            cwd=ROOT, stderr=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.DEVNULL,
        )  # fmt: skip
        killed: list[int] = []
        try:
            for _ in range(300):  # bounded: until it flies, at most 30 s
                if fleet.truth(0).mode == "OFFBOARD":
                    break
                await asyncio.sleep(0.1)
            assert fleet.truth(0).mode == "OFFBOARD"
            for _ in range(RESTARTS + 1):
                for _ in range(300):  # bounded: until a (new) worker runs, at most 30 s
                    workers = [p for p in planner_workers(proc.pid) if p not in killed]
                    if workers or proc.returncode is not None:
                        break
                    await asyncio.sleep(0.1)
                assert workers, f"no planner worker (serve exit {proc.returncode})"
                await asyncio.sleep(2.0)  # it starts and plans (a spawn imports for ~1 s)
                os.kill(workers[0], signal.SIGKILL)
                killed.append(workers[0])
            _, err = await asyncio.wait_for(proc.communicate(), 60.0)
        finally:
            if proc.returncode is None:
                proc.kill()
                await proc.wait()
        await asyncio.sleep(0.3)
        state = fleet.truth(0)
    assert proc.returncode == 1
    assert state.mode == "HOLD" and state.armed
    messages = [json.loads(x)["msg"] for x in err.decode().splitlines() if x.startswith("{")]
    assert sum("starting a new one" in m for m in messages) == RESTARTS
    assert any("could not be restarted" in m for m in messages)
    assert sum("replan" in m and "failed" in m for m in messages) <= RESTARTS + 2
