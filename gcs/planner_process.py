"""The fleet planner in a worker process, so that its CPU-bound rounds do not share the
ground station's GIL with the 50 Hz setpoint tasks (and, in `swarm-gcs sim`, the simulator).

Measured on this 2-core machine: a 24-drone replan takes about 0.8 s on an idle core, but
1.5 s or more in a thread of the process that also runs 24 setpoint streams and the simulated
fleet, because both want the GIL. In its own process it has a core to itself.

The worker keeps one `planner.fleet.FleetPlanner` for its whole life (its warm starts and
fallbacks live there). `plan(request)` is blocking and meant for `asyncio.to_thread`; one
request at a time.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import threading
from multiprocessing.connection import Connection
from typing import Any

from gcs.exceptions import GcsError
from planner.config import PlannerConfig
from planner.plan import FleetPlan, ReplanRequest

logger = logging.getLogger(__name__)

START_TIMEOUT = 60.0
"""[s] for the worker to import the planner and answer."""
STOP_TIMEOUT = 5.0
"""[s] for the worker to exit before it is terminated."""


def _worker(config: PlannerConfig, conn: Connection) -> None:
    from planner.fleet import FleetPlanner

    planner = FleetPlanner(config)
    conn.send("ready")
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            return
        if message is None:
            return
        if message == "reset":
            planner.reset()
            continue
        try:
            conn.send(("ok", planner.plan(message)))
        except Exception as e:  # reported to the station, which keeps the previous plans
            conn.send(("error", f"{type(e).__name__}: {e}"))


class ProcessPlanner:
    """A `FleetPlanner` running in a child process (spawned: no fork of MAVSDK's threads)."""

    def __init__(self, config: PlannerConfig) -> None:
        ctx = mp.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._process: Any = ctx.Process(
            target=_worker, args=(config, child), name="fleet-planner", daemon=True
        )
        self._process.start()
        child.close()
        self._lock = threading.Lock()
        self._ready = False

    def wait_ready(self, timeout: float = START_TIMEOUT) -> None:
        """Block until the worker has imported the planner."""
        if self._ready:
            return
        if not self._conn.poll(timeout):
            raise GcsError(f"the planner process did not start within {timeout:g} s")
        if self._conn.recv() != "ready":
            raise GcsError("the planner process sent an unexpected greeting")
        self._ready = True

    def plan(self, request: ReplanRequest) -> FleetPlan:
        with self._lock:
            self.wait_ready()
            try:
                self._conn.send(request)
                status, value = self._conn.recv()
            except (EOFError, OSError) as e:
                raise GcsError(f"the planner process is gone ({e})") from e
        if status != "ok":
            raise GcsError(f"the planner failed: {value}")
        result: FleetPlan = value
        return result

    def reset(self) -> None:
        with self._lock:
            self._conn.send("reset")

    def close(self) -> None:
        """Stop the worker (waits for a replan in progress, up to `STOP_TIMEOUT`)."""
        if self._process is None:
            return
        try:
            self._conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self._process.join(STOP_TIMEOUT)
        if self._process.is_alive():
            logger.warning("the planner process did not stop: terminating it")
            self._process.terminate()
            self._process.join(STOP_TIMEOUT)
        self._conn.close()
        self._process = None
