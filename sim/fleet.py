"""A fleet of simulated vehicles in one asyncio loop, stepped in real time, with a truth log.

Usage::

    async with SimFleet([Spawn((0.0, 0.0, -1.0)), Spawn((0.0, 1.0, -1.0))]) as fleet:
        ...  # vehicle i talks MAVLink to udpin://127.0.0.1:14540+i
        fleet.truth(0).position_ned

One task drives every vehicle: each tick it integrates the physics up to the loop clock in
fixed substeps (catching up if the loop was late, never blocking it), records truth rows,
then sends the telemetry that is due.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import logging
import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from sim.exceptions import SimError, SpawnError
from sim.link import MavlinkLink
from sim.params import VehicleParams
from sim.vehicle import SYSTEM_IDS, SimVehicle, TruthState

__all__ = ["SimFleet", "Spawn", "TruthRow", "TruthState", "VehicleParams", "TRUTH_COLUMNS"]

logger = logging.getLogger(__name__)

TICK = 0.005
"""Seconds between fleet ticks (physics catch-up + telemetry)."""
MAX_CATCH_UP = 0.5
"""Largest simulated time [s] made up in one tick; a longer stall is skipped with a warning."""
TRUTH_COLUMNS = (
    "t",
    "sysid",
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "roll",
    "pitch",
    "yaw",
    "thrust",
    "mode",
    "armed",
)
"""Columns of the truth log (NED, SI units, angles in rad)."""
TRUTH_MEMORY = 200_000
"""Truth rows kept in memory (``SimFleet.truth_rows``); older rows are dropped."""

TruthRow = tuple[float, int, float, float, float, float, float, float, float, float, float, float,
                 str, int]


@dataclass(frozen=True)
class Spawn:
    """Where and how one vehicle starts.

    Attributes:
        position_ned: Position in [m] in the vehicle's local NED frame; ground is z = 0, so an
            airborne spawn has z < 0. A landed spawn is put on the ground (z = 0).
        airborne: True: hovering at the position, armed, mode HOLD. False: landed, disarmed.
        yaw: Heading in [rad] (0 north, pi/2 east).
    """

    position_ned: tuple[float, float, float]
    airborne: bool = True
    yaw: float = 0.0


class SimFleet:
    """Many simulated vehicles sharing one event loop.

    Args:
        spawns: One spawn per vehicle; vehicle i has system id ``i % 254 + 1``
            (`sim.vehicle.system_id`: ids repeat from vehicle 254 on, each on its own port).
        params: Parameters for every vehicle, or one per vehicle.
        host: Where the vehicles send (and bind their sockets).
        base_port: Vehicle i sends to ``host:base_port + i``.
        gcs_port: If set, every vehicle also sends to ``host:gcs_port`` (e.g. 14550 for
            QGroundControl); one port carries one system id each, so at most 254 vehicles.
        truth_log: CSV file written with :data:`TRUTH_COLUMNS` at ``truth_rate_hz``.
        truth_memory: Truth rows kept in ``truth_rows`` (None: all); beyond it the oldest go,
            with a warning.
        truth_rate_hz: Rate of truth rows in [Hz].
        bind_host: Address the vehicles' sockets bind to (ephemeral ports); default ``host``
            when it is a loopback address, else all interfaces (``0.0.0.0``).
    """

    def __init__(
        self,
        spawns: Sequence[Spawn],
        *,
        params: VehicleParams | Sequence[VehicleParams] = VehicleParams(),  # noqa: B008
        host: str = "127.0.0.1",
        base_port: int = 14540,
        gcs_port: int | None = None,
        truth_log: str | Path | None = None,
        truth_rate_hz: float = 50.0,
        bind_host: str | None = None,
        truth_memory: int | None = TRUTH_MEMORY,
    ) -> None:
        if isinstance(params, VehicleParams):
            per_vehicle = [params] * len(spawns)
        else:
            per_vehicle = list(params)
            if len(per_vehicle) != len(spawns):
                raise SimError(
                    f"{len(per_vehicle)} VehicleParams for {len(spawns)} spawns; "
                    "give one per spawn or a single one for all"
                )
        rates = {p.physics_rate_hz for p in per_vehicle}
        if len(rates) > 1:
            raise SimError(f"physics_rate_hz differs between vehicles ({sorted(rates)}); use one")
        if not (math.isfinite(truth_rate_hz) and truth_rate_hz > 0):
            raise SimError(f"truth_rate_hz = {truth_rate_hz!r}, expected > 0")
        if not 0 < base_port + len(spawns) - 1 < 65536 or base_port <= 0:
            raise SimError(f"base_port {base_port} + {len(spawns)} vehicles leaves 1..65535")
        if gcs_port is not None and len(spawns) > SYSTEM_IDS:
            raise SimError(
                f"{len(spawns)} vehicles on one gcs_port {gcs_port}: system ids repeat after "
                f"{SYSTEM_IDS} vehicles; use at most {SYSTEM_IDS} with a shared port, or none"
            )
        self.host = host
        if bind_host is None:
            bind_host = host if host.startswith("127.") or host == "localhost" else "0.0.0.0"
        self.bind_host = bind_host
        self.base_port = base_port
        self.gcs_port = gcs_port
        self.dt = 1.0 / per_vehicle[0].physics_rate_hz if per_vehicle else 1.0 / 250.0
        self.vehicles: list[SimVehicle] = []
        for i, (spawn, p) in enumerate(zip(spawns, per_vehicle)):
            position = _check_spawn(i, spawn)
            destinations = [(host, base_port + i)]
            if gcs_port is not None:
                destinations.append((host, gcs_port))
            self.vehicles.append(
                SimVehicle(i, position, spawn.yaw, spawn.airborne, p, destinations)
            )
        self.sim_time = 0.0
        self.truth_period = 1.0 / truth_rate_hz
        self._next_truth = 0.0
        # None keeps every row; a bound drops the oldest, with a warning (the truth log file,
        # if any, keeps them all).
        self.truth_rows: deque[TruthRow] = deque(maxlen=truth_memory)
        self._warned_memory = False
        self._truth_path = Path(truth_log) if truth_log is not None else None
        self._truth_file: IO[str] | None = None
        self._truth_writer: Any = None
        self._task: asyncio.Task[None] | None = None
        self._t0 = 0.0
        self.skipped_time = 0.0
        self._state = "new"

    def __len__(self) -> int:
        return len(self.vehicles)

    def _set_state(self, state: str) -> None:
        logger.info("fleet of %d: %s -> %s", len(self.vehicles), self._state, state)
        self._state = state

    @property
    def state(self) -> str:
        """new, running, stopped, or failed (the stepping task raised; see the log)."""
        return self._state

    # lifecycle ---------------------------------------------------------------------------
    async def start(self) -> None:
        """Bind one UDP socket per vehicle and start stepping in real time."""
        if self._state != "new":
            raise SimError(f"fleet is {self._state}; a SimFleet starts once")
        loop = asyncio.get_running_loop()
        try:
            for v in self.vehicles:
                await loop.create_datagram_endpoint(
                    _protocol_factory(v), local_addr=(self.bind_host, 0)
                )
        except OSError as e:
            for v in self.vehicles:
                v.link.close()
            raise SimError(f"cannot open a UDP socket on {self.bind_host}: {e}") from e
        if self._truth_path is not None:
            try:
                self._truth_path.parent.mkdir(parents=True, exist_ok=True)
                self._truth_file = open(self._truth_path, "w", newline="", encoding="utf-8")
            except OSError as e:
                for v in self.vehicles:
                    v.link.close()
                raise SimError(
                    f"cannot write the truth log {self._truth_path}: {e}; pick a writable path"
                ) from e
            self._truth_writer = csv.writer(self._truth_file)
            self._truth_writer.writerow(TRUTH_COLUMNS)
        self._t0 = loop.time() - self.sim_time
        self._set_state("running")
        self._task = asyncio.create_task(self._run(), name="sim-fleet")
        self._task.add_done_callback(self._on_task_done)

    async def stop(self) -> None:
        """Cancel the stepping task, close every socket, flush and close the truth log."""
        if self._state == "stopped":
            return
        if self._task is not None:
            self._task.cancel()
            # A task that died was logged by _on_task_done; stopping still cleans up.
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await self._task
            self._task = None
        for v in self.vehicles:
            v.link.close()
        if self._truth_file is not None:
            self._truth_file.flush()
            self._truth_file.close()
            self._truth_file = None
            self._truth_writer = None
        self._set_state("stopped")

    async def __aenter__(self) -> SimFleet:
        await self.start()
        return self

    async def __aexit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        await self.stop()

    def _on_task_done(self, task: asyncio.Task[None]) -> None:
        if not task.cancelled() and task.exception() is not None:
            error = task.exception()
            logger.error("fleet: stepping task died; vehicles are frozen", exc_info=error)
            self._set_state("failed")

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            now = loop.time() - self._t0
            self.advance_to(now, MAX_CATCH_UP)
            for v in self.vehicles:
                v.send_due(self.sim_time)
            await asyncio.sleep(TICK)

    # stepping ----------------------------------------------------------------------------
    def advance_to(self, t: float, max_catch_up: float | None = None) -> int:
        """Integrate every vehicle in fixed steps up to simulated time ``t`` [s].

        Args:
            t: Simulated time to reach, in [s].
            max_catch_up: If set, at most this much simulated time [s] is integrated; the
                rest is skipped (logged), so a stalled loop does not freeze the vehicles.

        Returns the number of steps taken. Used by the real-time task, and directly (without
        sockets) by benchmarks and offline tests. A truth row is taken before each step that
        reaches the next truth time, so a row at time t holds the state at t.
        """
        behind = t - self.sim_time
        if max_catch_up is not None and behind > max_catch_up:
            skipped = behind - max_catch_up
            logger.warning("fleet: loop stalled, skipping %.3f s of simulation", skipped)
            self.skipped_time += skipped
            self.sim_time += skipped
            for v in self.vehicles:
                v.time += skipped
        n = int((t - self.sim_time) / self.dt + 1e-9)
        vehicles = self.vehicles
        for _ in range(n):
            if self.sim_time + 1e-9 >= self._next_truth:
                self._record_truth()
            for v in vehicles:
                v.step()
            self.sim_time += self.dt
        return n

    def _record_truth(self) -> None:
        self._next_truth += self.truth_period
        if self._next_truth < self.sim_time:
            self._next_truth = self.sim_time + self.truth_period
        writer = self._truth_writer
        for v in self.vehicles:
            p = v.physics
            row: TruthRow = (
                round(self.sim_time, 6),
                v.sysid,
                p.x,
                p.y,
                p.z,
                p.vx,
                p.vy,
                p.vz,
                p.roll,
                p.pitch,
                p.yaw,
                p.thrust,
                v.mode.name,
                int(v.armed),
            )
            if len(self.truth_rows) == self.truth_rows.maxlen and not self._warned_memory:
                self._warned_memory = True
                logger.warning(
                    "fleet: more than %d truth rows; the oldest are dropped from memory%s",
                    self.truth_rows.maxlen,
                    " (the truth log keeps them)" if self._truth_path else "",
                )
            self.truth_rows.append(row)
            if writer is not None:
                writer.writerow(row)

    # access ------------------------------------------------------------------------------
    def truth(self, i: int) -> TruthState:
        """The true state of vehicle i (0-based)."""
        return self.vehicles[i].truth()

    def kill(self, i: int) -> None:
        """Vehicle i goes silent at once and freezes where it is (the lost vehicle)."""
        self.vehicles[i].kill()

    def address(self, i: int) -> tuple[str, int]:
        """The local (host, port) vehicle i sends from and listens on (after start)."""
        addr = self.vehicles[i].link.local_address
        if addr is None:
            raise SimError(f"vehicle {i} has no socket; call start() first")
        return addr


def _protocol_factory(v: SimVehicle) -> Callable[[], MavlinkLink]:
    return lambda: v.link


def _check_spawn(i: int, spawn: Spawn) -> tuple[float, float, float]:
    pos = tuple(float(c) for c in spawn.position_ned)
    if len(pos) != 3 or not all(math.isfinite(c) for c in pos):
        raise SpawnError(i, "position_ned", spawn.position_ned, "three finite numbers (NED, m)")
    if not math.isfinite(spawn.yaw):
        raise SpawnError(i, "yaw", spawn.yaw, "a finite angle in rad")
    if not spawn.airborne:
        return (pos[0], pos[1], 0.0)
    if pos[2] > 0.0:
        raise SpawnError(
            i, "position_ned", spawn.position_ned, "z <= 0 (NED z is down; the ground is z = 0)"
        )
    return (pos[0], pos[1], pos[2])
