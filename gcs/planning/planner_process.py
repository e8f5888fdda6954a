"""The fleet planner in a worker process, so that its CPU-bound rounds do not share the
ground station's GIL with the 50 Hz setpoint tasks (and, in `swarm-gcs sim`, the simulator).

Measured on this 2-core machine: a 24-drone replan takes about 0.8 s on an idle core, but
1.5 s or more in a thread of the process that also runs 24 setpoint streams and the simulated
fleet, because both want the GIL. In its own process it has a core to itself.

The worker keeps one `planner.agents.fleet.FleetPlanner` for its whole life (its warm starts and
fallbacks live there). The pipe carries typed messages: to the worker its `Configure` first,
then a `ReplanRequest` or `Stop`; back `Ready` once, then one `Planned` or `Failed` per request.
One request at a time; the station's deadline rule decides what a late answer is worth.

A worker imports the planner (1-3 s on this machine) before it is told what to plan, so the
station spawns it (`Worker`) while it connects the vehicles, whose estimation margin the
planner's configuration waits for.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing as mp
import signal
import threading
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

from gcs.exceptions import GcsError, PlannerUnavailableError
from planner.config import NetworkConfig, PlannerConfig
from planner.protocol.plan import FleetPlan, ReplanRequest

logger = logging.getLogger(__name__)

START_TIMEOUT = 60.0
"""[s] for the worker to import the planner and answer."""
STOP_TIMEOUT = 5.0
"""[s] for the worker to exit before it is terminated."""
RESTARTS = 3
"""Times a dead worker is replaced before the planner counts as unavailable."""


@dataclass(frozen=True)
class Ready:
    """The worker has built its planner."""


@dataclass(frozen=True)
class Configure:
    """What the worker plans with: the first message it is sent."""

    config: PlannerConfig
    network: NetworkConfig


@dataclass(frozen=True)
class Stop:
    """The worker is to exit."""


@dataclass(frozen=True)
class Planned:
    """The plans of one request."""

    result: FleetPlan


@dataclass(frozen=True)
class Failed:
    """The planner raised on one request.

    Attributes:
        error: "<exception type>: <message>".
    """

    error: str


ToWorker = Configure | ReplanRequest | Stop
FromWorker = Ready | Planned | Failed


def answer(planner: Any, request: ReplanRequest) -> Planned | Failed:
    """The worker's reply to one request (an exception becomes `Failed`)."""
    try:
        return Planned(planner.plan(request))
    except Exception as e:  # reported to the station, which keeps the previous plans
        return Failed(f"{type(e).__name__}: {e}")


def _worker(conn: Connection) -> None:
    # The station owns the worker's life (Stop, or the pipe's end): a Ctrl-C at the terminal
    # reaches the whole process group, and `serve` answers it by holding the fleet, which
    # must not lose its planner first.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    from planner.agents.fleet import FleetPlanner
    from planner.protocol.transport import network_transport

    try:
        first: ToWorker = conn.recv()
    except (EOFError, OSError):
        return  # never configured: a spare the station did not need
    if not isinstance(first, Configure):
        return
    planner = FleetPlanner(first.config, network_transport(first.network))
    conn.send(Ready())
    while True:
        try:
            message: ToWorker = conn.recv()
        except (EOFError, OSError):
            return
        if isinstance(message, Stop):
            return
        if isinstance(message, ReplanRequest):  # (a second Configure is not sent)
            conn.send(answer(planner, message))


class Worker:
    """A spawned worker process and the station's end of its pipe, not configured yet."""

    def __init__(self) -> None:
        ctx = mp.get_context("spawn")  # no fork of MAVSDK's threads
        self.conn, child = ctx.Pipe()
        self.process: Any = ctx.Process(target=_worker, args=(child,), name="fleet-planner",
                                        daemon=True)  # fmt: skip
        self.process.start()
        child.close()

    def close(self) -> None:
        """Stop a worker that was never configured (it exits at the pipe's end)."""
        self.conn.close()
        self.process.join(STOP_TIMEOUT)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(STOP_TIMEOUT)


class ProcessPlanner:
    """A `FleetPlanner` running in a child process (spawned: no fork of MAVSDK's threads);
    a `gcs.planning.backends.Planner`."""

    def __init__(
        self, config: PlannerConfig, network: NetworkConfig | None = None,
        worker: Worker | None = None,
    ) -> None:
        """`worker`: one spawned ahead (`Worker`), taken over; default: one spawned now."""
        self._config = config
        self._network = network or NetworkConfig()
        self._lock = threading.Lock()
        self.restarts = 0
        self._spawn(worker)

    def _spawn(self, worker: Worker | None = None) -> None:
        worker = worker or Worker()
        self._conn, self._process = worker.conn, worker.process
        self._ready = False
        try:
            self._conn.send(Configure(self._config, self._network))
        except (EOFError, OSError):
            pass  # it died already: `wait_ready` and the restarts say so

    def _restart_if_dead(self) -> None:
        """A dead worker (killed, crashed) is replaced, up to `RESTARTS` times in a life; it
        starts cold (no warm start, no fallbacks: the station's plans in flight cover that).

        Raises:
            PlannerUnavailableError: it could not be (restarts used up, or no start).
        """
        with self._lock:
            if self._process is None or self._process.is_alive():
                return
            reason = f"the worker exited with code {self._process.exitcode}"
            while True:  # a new worker that dies while starting uses up a restart too
                if self.restarts >= RESTARTS:
                    raise PlannerUnavailableError(f"{reason} after {self.restarts} restarts")
                self.restarts += 1
                logger.error(
                    "the planner process died (%s): starting a new one (%d of %d)",
                    reason, self.restarts, RESTARTS,
                )  # fmt: skip
                self._conn.close()
                self._spawn()
                try:
                    self.wait_ready()
                    return
                except GcsError as e:
                    reason = f"a new worker did not start: {e}"

    def _receive(self, timeout: float | None = None) -> FromWorker:
        if timeout is not None and not self._conn.poll(timeout):
            raise GcsError(f"the planner process did not start within {timeout:g} s")
        try:
            message: FromWorker = self._conn.recv()
        except (EOFError, OSError) as e:
            raise GcsError(f"the planner process is gone ({e})") from e
        return message

    def wait_ready(self, timeout: float = START_TIMEOUT) -> None:
        """Block until the worker has imported the planner."""
        if self._ready:
            return
        message = self._receive(timeout)
        if not isinstance(message, Ready):
            raise GcsError(f"the planner process greeted with {message!r}, not Ready")
        self._ready = True

    def plan_blocking(self, request: ReplanRequest) -> FleetPlan:
        """Send `request` and wait for its plans."""
        with self._lock:
            self.wait_ready()
            try:
                self._conn.send(request)
            except (EOFError, OSError) as e:
                raise GcsError(f"the planner process is gone ({e})") from e
            reply = self._receive()
        if isinstance(reply, Failed):
            raise GcsError(f"the planner failed: {reply.error}")
        if not isinstance(reply, Planned):
            raise GcsError(f"the planner process answered {reply!r} to a request")
        return reply.result

    async def start(self) -> None:
        await asyncio.to_thread(self.wait_ready)

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        await asyncio.to_thread(self._restart_if_dead)
        return await asyncio.to_thread(self.plan_blocking, request)

    def close_blocking(self) -> None:
        """Stop the worker (waits for a replan in progress, up to `STOP_TIMEOUT`)."""
        if self._process is None:
            return
        try:
            self._conn.send(Stop())
        except (OSError, BrokenPipeError):
            pass
        self._process.join(STOP_TIMEOUT)
        if self._process.is_alive():
            logger.warning("the planner process did not stop: terminating it")
            self._process.terminate()
            self._process.join(STOP_TIMEOUT)
        self._conn.close()
        self._process = None

    async def close(self) -> None:
        await asyncio.to_thread(self.close_blocking)
