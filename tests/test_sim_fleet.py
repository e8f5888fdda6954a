"""The fleet: many vehicles in one loop keep their telemetry rate; truth log; lifecycle."""

from __future__ import annotations

import asyncio
import csv
import time

import pytest
from conftest_sim import RawClient, free_base_port

from sim.exceptions import SimError, SpawnError
from sim.fleet import TRUTH_COLUMNS, SimFleet, Spawn, VehicleParams
from sim.spawns import grid_spawns
from sim.vehicle import SYSTEM_IDS, system_id

RATE = 40.0
"""[Hz] the least telemetry rate of each stream at the client (the streams run at 50 Hz)."""


async def test_ten_vehicles_keep_50_hz_telemetry(tmp_path) -> None:
    n = 10
    port = free_base_port(n)
    clients = [await RawClient.open(("127.0.0.1", port + i)) for i in range(n)]
    log = tmp_path / "truth.csv"
    spawns = [Spawn((0.0, float(i), -1.0)) for i in range(n)]
    try:
        async with SimFleet(spawns, base_port=port, truth_log=log) as fleet:
            await asyncio.sleep(0.5)
            t0 = time.monotonic()
            # A 4 s window: one scheduling hiccup of the shared CPU must not decide the rate.
            # Alone this loop (fleet and clients) takes a third of a core and sends 50.0 Hz; 40
            # Hz leaves room for the rest of the suite's processes (a fresh-clone run measured
            # 44.5 Hz once), and still fails a fleet that cannot keep up.
            await asyncio.sleep(4.0)
            t1 = time.monotonic()
            rates = []
            for i, c in enumerate(clients):
                msgs = [m for t, m in c.messages if t0 <= t < t1]
                lpn = [m for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
                assert {m.get_srcSystem() for m in msgs} == {i + 1}
                rates.append(len(lpn) / (t1 - t0))
                for name in ("ATTITUDE", "ATTITUDE_QUATERNION"):
                    count = sum(1 for m in msgs if m.get_type() == name)
                    assert count / (t1 - t0) >= RATE, (i, name, count)
            print(f"10 vehicles: LOCAL_POSITION_NED rates at the client {min(rates):.1f}..."
                  f"{max(rates):.1f} Hz")
            assert min(rates) >= RATE, rates
            duration = fleet.sim_time
            # the fleet skips what it is more than MAX_CATCH_UP (0.5 s) behind: a fleet
            # that keeps up skips nothing, but one fresh-clone suite run here had this
            # process (the fleet, its clients and pytest) stalled 0.523 s once (0.023 s
            # skipped, every rate still >= 40 Hz): a hiccup of the shared machine, not the fleet
            assert fleet.skipped_time < 0.1, fleet.skipped_time
            for i in range(n):  # everyone still hovering where spawned
                truth = fleet.truth(i)
                assert abs(truth.position_ned[1] - i) < 1e-6
                assert abs(truth.position_ned[2] + 1.0) < 1e-6
    finally:
        for c in clients:
            c.close()

    with open(log, newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == TRUTH_COLUMNS
    body = rows[1:]
    per_vehicle = [sum(1 for r in body if r[1] == str(i + 1)) for i in range(n)]
    assert min(per_vehicle) >= 50.0 * duration * 0.98, (per_vehicle, duration)
    first = dict(zip(TRUTH_COLUMNS, body[0]))
    assert first["mode"] == "HOLD" and first["armed"] == "1" and float(first["z"]) == -1.0


async def test_truth_rows_in_memory_and_rate() -> None:
    fleet = SimFleet([Spawn((0.0, 0.0, -1.0))], truth_rate_hz=100.0, base_port=free_base_port())
    fleet.advance_to(1.0)  # offline stepping, no sockets
    times = [r[0] for r in fleet.truth_rows]
    # Rows fall on 250 Hz physics steps: 100 rows per second, each 8 or 12 ms apart.
    assert len(times) == 100 and times[0] == 0.0
    assert all(0.0079 < b - a < 0.0121 for a, b in zip(times, times[1:]))
    assert abs((times[-1] - times[0]) / 99 - 0.01) < 1e-4


async def test_lifecycle_and_errors() -> None:
    port = free_base_port(2)
    fleet = SimFleet([Spawn((0.0, 0.0, -1.0)), Spawn((1.0, 0.0, -1.0))], base_port=port)
    assert len(fleet) == 2
    with pytest.raises(SimError, match="call start"):
        fleet.address(0)
    await fleet.start()
    assert fleet.address(0)[0] == "127.0.0.1" and fleet.address(0)[1] != fleet.address(1)[1]
    with pytest.raises(SimError, match="starts once"):
        await fleet.start()
    await fleet.stop()
    await fleet.stop()  # idempotent
    assert fleet.state == "stopped"

    with pytest.raises(SpawnError) as e:
        SimFleet([Spawn((0.0, 0.0, 1.0))])
    assert e.value.index == 0 and e.value.field == "position_ned"
    assert "z <= 0" in str(e.value)
    with pytest.raises(SpawnError, match="finite"):
        SimFleet([Spawn((0.0, float("nan"), -1.0))])
    with pytest.raises(SimError, match="one per spawn"):
        SimFleet([Spawn((0.0, 0.0, -1.0))], params=[VehicleParams(), VehicleParams()])
    # A landed spawn is put on the ground.
    fleet = SimFleet([Spawn((1.0, 2.0, -3.0), airborne=False)])
    truth = fleet.truth(0)
    assert truth.position_ned == (1.0, 2.0, 0.0) and not truth.armed and truth.landed


async def test_a_dying_stepping_task_is_logged_and_stop_still_cleans_up(caplog) -> None:
    fleet = SimFleet([Spawn((0.0, 0.0, -1.0))], base_port=free_base_port())

    def broken() -> None:
        raise RuntimeError("physics bug")

    fleet.vehicles[0].step = broken  # type: ignore[method-assign]
    await fleet.start()
    for _ in range(100):
        if fleet.state == "failed":
            break
        await asyncio.sleep(0.01)
    assert fleet.state == "failed"
    assert "stepping task died" in caplog.text
    await fleet.stop()
    assert fleet.state == "stopped" and fleet.vehicles[0].link.transport is None


async def test_unwritable_truth_log_is_a_sim_error(tmp_path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    fleet = SimFleet([Spawn((0.0, 0.0, -1.0))], base_port=free_base_port(),
                     truth_log=blocker / "truth.csv")
    with pytest.raises(SimError, match="cannot write the truth log"):
        await fleet.start()
    assert fleet.vehicles[0].link.transport is None


async def test_truth_rows_beyond_the_memory_bound_are_dropped_with_a_warning(caplog) -> None:
    fleet = SimFleet([Spawn((0.0, 0.0, -1.0))], truth_memory=10, base_port=free_base_port())
    with caplog.at_level("WARNING", logger="sim.fleet"):
        fleet.advance_to(1.0)  # offline: 50 rows wanted, 10 kept
    assert len(fleet.truth_rows) == 10
    assert "oldest are dropped" in caplog.text
    unbounded = SimFleet([Spawn((0.0, 0.0, -1.0))], truth_memory=None, base_port=free_base_port())
    unbounded.advance_to(1.0)
    assert len(unbounded.truth_rows) >= 50


def test_system_ids_wrap_past_254_vehicles_each_on_its_own_port() -> None:
    # Built, not flown: ids and ports are fixed at construction.
    count = 300
    fleet = SimFleet(grid_spawns(count), base_port=20000)
    ids = [v.sysid for v in fleet.vehicles]
    assert ids[:3] == [1, 2, 3] and ids[253] == 254 and ids[254] == 1 and ids[299] == 46
    assert ids == [system_id(i) for i in range(count)] and max(ids) == SYSTEM_IDS
    ports = [v.link.destinations[0][1] for v in fleet.vehicles]
    assert ports == list(range(20000, 20000 + count))
    # Every vehicle's codec packs its frames (a system id above 255 could not be packed).
    last = fleet.vehicles[-1].link.encoder
    frame = last.heartbeat_encode(2, 12, 0, 0, 0).pack(last)
    assert frame[5] == 46  # MAVLink 2: byte 5 is the sender's system id


def test_a_shared_gcs_port_carries_at_most_254_vehicles() -> None:
    SimFleet(grid_spawns(SYSTEM_IDS), base_port=20000, gcs_port=14550)
    with pytest.raises(SimError, match="system ids repeat after 254 vehicles"):
        SimFleet(grid_spawns(SYSTEM_IDS + 1), base_port=20000, gcs_port=14550)
