"""The fleet in a process of its own: its vehicles talk MAVLink on loopback, a kill reaches the
child, stop brings back every truth row and its companions' summaries (a .tlog recorder on
the GCS output), and a child that cannot start or dies says so."""

from __future__ import annotations

import asyncio
import functools
import os
import time

import pytest
from conftest_sim import RawClient, free_base_port

from gcs.results.tlog import TlogRecorder
from sim.exceptions import SimError
from sim.fleet import Spawn
from sim.fleet_process import FleetProcess


async def test_the_fleet_flies_in_its_own_process_and_hands_back_its_truth(tmp_path) -> None:
    port = free_base_port(3)
    clients = [await RawClient.open(("127.0.0.1", port + i)) for i in range(2)]
    tlogs = {1: tmp_path / "v0.tlog", 2: tmp_path / "v1.tlog"}
    fleet = FleetProcess(
        [Spawn((0.0, 0.0, -1.0)), Spawn((0.0, 2.0, -1.5))], base_port=port, gcs_port=port + 2,
        truth_log=tmp_path / "truth.csv",
        companions=[functools.partial(TlogRecorder, tlogs, port + 2)],
    )  # fmt: skip
    try:
        await fleet.start()
        assert fleet.state == "running"
        for i, c in enumerate(clients):
            beat = await c.wait_message("HEARTBEAT", timeout=5.0, since=0.0)
            assert beat.get_srcSystem() == i + 1
            assert c.peer == fleet.address(i)  # the vehicle sends from the address it reports
        # the parent's sim time is the child's: the stepping clock is the shared monotonic one
        assert 0.0 < fleet.sim_time < 60.0
        fleet.kill(1)
        killed_at = fleet.sim_time
        await asyncio.sleep(0.5)
        since = time.monotonic()
        await asyncio.sleep(0.5)
        assert clients[0].of_type("HEARTBEAT", since) or clients[0].of_type(
            "LOCAL_POSITION_NED", since
        )
        assert not clients[1].messages or clients[1].messages[-1][0] < since  # silent
        ended = fleet.sim_time
        await fleet.stop()
    finally:
        for c in clients:
            c.close()
        await fleet.stop()
    assert fleet.state == "stopped"
    rows = fleet.truth_rows
    assert {r[1] for r in rows} == {1, 2}
    last = max(r[0] for r in rows)
    assert ended - 0.1 < last < ended + 1.0  # every row up to the stop came back
    first = next(r for r in rows if r[1] == 2)
    assert first[2:5] == (0.0, 2.0, -1.5) and first[12] == "HOLD"
    assert sum(1 for r in rows if r[1] == 1) >= 50 * (last - 0.1) * 0.9  # 50 Hz
    assert fleet.skipped_time == 0.0
    assert 0.0 < fleet.cpu_fraction < 2.0
    assert (tmp_path / "truth.csv").read_text().count("\n") == len(rows) + 1
    assert killed_at < last
    with pytest.raises(SimError, match="not in the fleet of 2"):
        fleet.kill(2)
    # the recorder ran in the child: its counts came back, and the files hold that many
    (packets,) = fleet.summaries
    assert packets[1] > packets[2] > 0  # vehicle 2 went silent at the kill
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    for sysid, path in tlogs.items():
        log = mavutil.mavlink_connection(str(path))
        read = 0
        while (msg := log.recv_match()) is not None and read <= packets[sysid]:
            assert msg.get_srcSystem() == sysid
            read += 1
        assert read == packets[sysid]


async def test_a_fleet_that_cannot_start_raises_the_childs_reason() -> None:
    fleet = FleetProcess([Spawn((0.0, 0.0, -1.0))], base_port=70000)
    with pytest.raises(SimError, match="did not start: .*base_port 70000"):
        await fleet.start()
    assert fleet.state == "failed"
    await fleet.stop()  # nothing left to stop


async def test_a_child_that_dies_loses_the_truth_loudly() -> None:
    fleet = FleetProcess([Spawn((0.0, 0.0, -1.0))], base_port=free_base_port(1))
    await fleet.start()
    fleet._process.kill()
    fleet._process.join(5.0)
    with pytest.raises(SimError, match="did not stop cleanly .*truth rows are lost"):
        await fleet.stop()
    assert fleet.state == "failed" and fleet.truth_rows == ()
