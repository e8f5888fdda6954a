"""The station's side of onboard execution: the mission order out, the fleet's reports in.

`Supervisor` holds the station's liveliness token (``alive/station``: the companions see it go
when the station or its link dies), puts the `MissionOrder` (the flight's epoch and mode) on
``onboard/mission`` every `ORDER_PERIOD` and at each change, goal changes on ``goal/<drone>``,
and keeps the latest `DroneReport` of every companion. It opens no vehicle link: a station
that dies, or is restarted and attaches to a flying fleet, changes nothing of the flight.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import math
import threading
import time
from collections.abc import Iterable
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.exceptions import GcsError
from gcs.onboard.clock_offsets import ClockOffsets
from gcs.onboard.messages import (
    DroneReport,
    MissionOrder,
    Mode,
    encode_order,
    received_report,
)
from gcs.onboard.onboard_planner import WARMUP_LEAD
from gcs.station.operator.goals import goal_key
from planner.protocol.zenoh_transport import (
    DropLog,
    mission_key,
    state_key,
    station_alive_key,
)

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

ORDER_PERIOD = 1.0
"""[s] Between two puts of the same order (a companion that starts late or lost one catches up)."""
READY_PHASES = frozenset({"waiting"})
"""A companion in this phase hovers and waits for the order to start."""
FLYING_PHASES = frozenset({"flying"})


class Supervisor:
    """The supervising station of fleet `fleet` of `size` drones over `session` (the caller's).

    Attributes:
        order: The order in force (None before `start`, or `attach` to a flying fleet).
        drops: Reports dropped, by reason.
    """

    def __init__(self, session: Any, fleet: str, size: int) -> None:
        self.session = session
        self.fleet = fleet
        self.size = size
        self.order: MissionOrder | None = None
        self.drops = DropLog(f"companion reports of fleet {fleet}")
        self.offsets = ClockOffsets("the station")
        """The companions' clocks against the station's, whose epoch they start by."""
        self._lock = threading.Condition()
        self._reports: dict[int, tuple[DroneReport, float]] = {}
        self._publisher = session.declare_publisher(mission_key(fleet))
        self._subscriber = session.declare_subscriber(state_key(fleet), self._on_report)
        self._token = session.liveliness().declare_token(station_alive_key(fleet))
        self._task: asyncio.Task[None] | None = None

    def _on_report(self, sample: Any) -> None:  # zenoh's thread
        report = received_report(sample, self.fleet, self.size, self.drops)
        if report is None:
            return
        self.offsets.observe(report.drone, report.sent)
        with self._lock:
            self._reports[report.drone] = (report, time.monotonic())
            self._lock.notify_all()

    # ------------------------------------------------------------------ the fleet
    def reports(self) -> dict[int, DroneReport]:
        """The latest report of each drone heard."""
        with self._lock:
            return {i: r for i, (r, _) in self._reports.items()}

    def age(self, drone: int) -> float:
        """[s] since drone's last report (inf: never heard)."""
        with self._lock:
            got = self._reports.get(drone)
        return float("inf") if got is None else time.monotonic() - got[1]

    def states(self) -> tuple[Array, Array]:
        """Positions [m] and velocities [m/s] as reported, shape (M, 3) each (NaN: unheard)."""
        p, v = np.full((self.size, 3), np.nan), np.full((self.size, 3), np.nan)
        for i, r in self.reports().items():
            p[i], v[i] = r.position, r.velocity
        return p, v

    async def wait_for(self, phases: frozenset[str], drones: Iterable[int] | None = None,
                       timeout: float = 60.0) -> None:
        """Until every drone of `drones` (default: all) reports one of `phases`; GcsError
        naming the others after `timeout` [s]."""
        wanted = set(range(self.size) if drones is None else drones)
        end = time.monotonic() + timeout
        while True:
            reports = self.reports()
            missing = sorted(i for i in wanted if i not in reports
                             or reports[i].phase not in phases)
            if not missing:
                return
            if time.monotonic() > end:
                seen = {i: reports[i].phase for i in missing if i in reports}
                raise GcsError(
                    f"companions of drones {missing} of fleet {self.fleet!r} not {sorted(phases)} "
                    f"within {timeout:g} s (reported: {seen or 'nothing'}); start them with "
                    f"`swarm-gcs onboard FLEET.toml --drone I` on the same zenoh network")
            await asyncio.sleep(0.1)

    # ------------------------------------------------------------------ orders
    def start(self, lead: float) -> MissionOrder:
        """Order the flight to start `lead` [s] from now."""
        return self._put(MissionOrder(time.time() + lead, "fly", 0))

    def attach(self, order: MissionOrder) -> None:
        """Take over `order` (a restarted station, from the companions' reports it learns)."""
        self._put(order)

    def command(self, mode: Mode) -> MissionOrder:
        """Every companion to `mode` ("fly", "hold" or "land")."""
        if self.order is None:
            raise GcsError(f"no flight to {mode}: start it first")
        return self._put(MissionOrder(self.order.epoch, mode, self.order.seq + 1))

    def set_goal(self, drone: int, goal: npt.ArrayLike) -> None:
        """Send drone `drone` to `goal` [m] (fleet frame), as `serve`'s goal key does."""
        g = [float(c) for c in np.asarray(goal, float).reshape(3)]
        self.session.put(goal_key(self.fleet, drone), json.dumps(g))

    def time(self) -> float:
        """Station time [s]: 0 at the order's epoch (-inf before any)."""
        return -float("inf") if self.order is None else time.time() - self.order.epoch

    def _put(self, order: MissionOrder) -> MissionOrder:
        self.order = order
        self._publisher.put(encode_order(order, self.fleet))
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._repeat(), name="orders")
        return order

    async def _repeat(self) -> None:
        while True:
            await asyncio.sleep(ORDER_PERIOD)
            if self.order is not None:
                self._publisher.put(encode_order(self.order, self.fleet))

    async def close(self) -> None:
        """Stop the orders and withdraw the token (the session stays the caller's)."""
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        for obj in (self._token, self._subscriber, self._publisher):
            try:
                obj.undeclare()
            except Exception as e:  # already closed
                logger.debug("undeclare: %s", e)


STATUS_PERIOD = 5.0
"""[s] Between two status lines of `supervise`."""
START_LEAD = WARMUP_LEAD + 1.0
"""[s] From the start order to the flight's epoch: the order's way to every companion, then
their warm-up rounds."""
END_TIMEOUT = 15.0
"""[s] `supervise` waits this long for every companion to report its vehicle held or landed."""
END_PHASES = frozenset({"done", "stopped"})


async def supervise(session: Any, fleet: str, size: int, ready_timeout: float,
                    duration: float | None, stop: asyncio.Event, land: bool) -> Supervisor:
    """`serve` with onboard execution: start the companions' flight (or attach to the one in
    progress), log a status line every `STATUS_PERIOD`, and once `duration` [s] of flight has
    passed (None: never) or `stop` is set order hold (or `land`). Returns the (closed)
    supervisor, its last reports in it."""
    supervisor = Supervisor(session, fleet, size)
    try:
        if await reattach(supervisor) is None:
            waiting = asyncio.create_task(supervisor.wait_for(READY_PHASES, None,
                                                              ready_timeout))
            stopped = asyncio.create_task(stop.wait())
            await asyncio.wait({waiting, stopped}, return_when=asyncio.FIRST_COMPLETED)
            stopped.cancel()
            if not waiting.done():
                waiting.cancel()
                await asyncio.gather(waiting, return_exceptions=True)
                return supervisor
            waiting.result()
            supervisor.start(START_LEAD)
            logger.info("fleet %r: the flight starts in %.1f s", fleet, START_LEAD)
        end = math.inf if duration is None else duration
        while not stop.is_set() and supervisor.time() < end:
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(stop.wait(), min(STATUS_PERIOD,
                                                        max(end - supervisor.time(), 0.01)))
            log_status(supervisor)
        supervisor.command("land" if land else "hold")
        logger.info("fleet %r: %s ordered at t=%.1f s", fleet, "land" if land else "hold",
                    supervisor.time())
        with contextlib.suppress(GcsError):
            await supervisor.wait_for(END_PHASES, None, END_TIMEOUT)
        log_status(supervisor)
        return supervisor
    finally:
        await supervisor.close()


async def reattach(supervisor: Supervisor, listen: float = 2 * ORDER_PERIOD
                   ) -> MissionOrder | None:
    """A (re)started station's first step: listen `listen` [s] to the companions' reports and,
    when some fly, take over the order they follow (the newest); None when none flies."""
    await asyncio.sleep(listen)
    reports = supervisor.reports().values()
    flying = [r.order for r in reports if r.order is not None and r.phase in FLYING_PHASES]
    if not flying:
        return None
    order = max(flying, key=lambda o: o.seq)
    supervisor.attach(order)
    logger.info("attached to the flight in progress of fleet %r (epoch %.3f, t=%.1f s): %d of "
                "%d companions flying", supervisor.fleet, order.epoch, supervisor.time(),
                len(flying), supervisor.size)
    return order


def log_status(supervisor: Supervisor) -> None:
    """One line: each drone's phase, link, position and distance to its reference."""
    reports = supervisor.reports()
    rows = []
    for i in range(supervisor.size):
        r = reports.get(i)
        if r is None:
            rows.append(f"{i}: unheard")
            continue
        to_go = float(np.linalg.norm(r.position - r.reference))
        delay = supervisor.offsets.offset(i)  # its clock behind the station's, plus latency
        rows.append(f"{i}: {r.phase}/{r.link} at {np.round(r.position, 2).tolist()} "
                    f"{to_go:.2f} m to go, {r.deadline_misses}/{r.replans} misses, "
                    f"{supervisor.age(i):.1f} s ago, least delay {1e3 * delay:+.1f} ms")
    logger.info("t=%.1f s %s", supervisor.time(), "; ".join(rows))
