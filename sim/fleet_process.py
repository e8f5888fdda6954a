"""A `SimFleet` in a process of its own, driven from another asyncio program.

The simulated vehicles stand in for real ones, which do not share the ground station's CPU
time or its GIL. In one process with the station, the fleet's physics (0.2 core at 24
vehicles, 0.36 at 50, `benchmarks/bench_sim.py`) and the station's setpoint tasks delay each
other; on a loaded machine the station's stale feedback then shakes the vehicles and they
fly off. In its own process the fleet is scheduled on its own, as real vehicles would be.

The parent keeps what a composition needs of a fleet: the vehicles' addresses, the sim time
(the child's stepping clock is the same monotonic clock as the parent's), `kill`, and after
`stop` the truth rows, the skipped time and the child's CPU load while it stepped. The pipe
carries typed messages: to the child `Kill` and `Stop`; back `Started` once, then `Stopped`
(or `Crashed`).

Companions run in the child beside the fleet, for work that belongs with the vehicles rather
than the station: `swarm-gcs sim` records the fleet's GCS output to .tlog files there, since
decoding every packet in Python costs the station's process a tenth of a core at 50 vehicles.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing as mp
import signal
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any, Protocol

from sim.exceptions import SimError
from sim.fleet import SimFleet, Spawn, TruthRow
from sim.params import VehicleParams

__all__ = ["Companion", "FleetProcess"]

logger = logging.getLogger(__name__)

START_TIMEOUT = 60.0
"""[s] for the child to import the simulator and bind its sockets."""
STOP_TIMEOUT = 10.0
"""[s] for the child to stop its fleet and send the truth rows back."""
LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s [fleet process]: %(message)s"
PROCESS_NAME = "swarm-sim-fleet"
"""The child's name in ps, top and /proc/PID/comm (Linux): the vehicles, not the station."""


def _name_process(name: str) -> None:
    """Name this process (`prctl(PR_SET_NAME)`, Linux; elsewhere nothing)."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)  # 15: PR_SET_NAME
    except (OSError, AttributeError):
        pass


class Companion(Protocol):
    """Something run in the fleet's process beside it: started before the fleet, stopped
    after it; its `summary()` (picklable) comes back to the parent."""

    async def start(self) -> None: ...

    async def stop(self) -> None: ...

    def summary(self) -> Any: ...


@dataclass(frozen=True)
class Kill:
    """Vehicle `index` (0-based) goes silent and freezes."""

    index: int


@dataclass(frozen=True)
class Stop:
    """Stop the fleet and send `Stopped`."""


@dataclass(frozen=True)
class Started:
    """The fleet runs.

    Attributes:
        addresses: (host, port) each vehicle sends from and listens on.
        t0: The monotonic time [s] (`time.monotonic`) at which the sim time was 0.
        cpu_seconds: [s] CPU time of the child process so far (its start-up).
    """

    addresses: tuple[tuple[str, int], ...]
    t0: float
    cpu_seconds: float


@dataclass(frozen=True)
class Stopped:
    """The fleet has stopped.

    Attributes:
        truth_rows: Every truth row of the flight (`sim.fleet.TRUTH_COLUMNS`).
        skipped_time: [s] simulated time skipped because the child's loop stalled.
        cpu_seconds: [s] CPU time of the child process.
        state: The fleet's final state before stopping (running, or failed).
        summaries: Each companion's `summary()`, in order.
    """

    truth_rows: tuple[TruthRow, ...]
    skipped_time: float
    cpu_seconds: float
    state: str
    summaries: tuple[Any, ...]


@dataclass(frozen=True)
class Crashed:
    """The child failed: "<exception type>: <message>"."""

    error: str


class FleetProcess:
    """A `SimFleet(spawns, **options)` stepped in a spawned child process.

    Args:
        spawns: One per vehicle (as `SimFleet`).
        params: Every vehicle's parameters (as `SimFleet`).
        host, base_port, gcs_port, truth_log: As `SimFleet`; the child writes the truth log.
        companions: Picklable factories (module-level callables, `functools.partial`) of
            `Companion`s, built and run in the child; their summaries are in `summaries`
            after `stop`.
    """

    def __init__(
        self,
        spawns: list[Spawn],
        *,
        params: VehicleParams = VehicleParams(),  # noqa: B008
        host: str = "127.0.0.1",
        base_port: int = 14540,
        gcs_port: int | None = None,
        truth_log: str | Path | None = None,
        companions: Sequence[Callable[[], Companion]] = (),
    ) -> None:
        self._options: dict[str, Any] = {
            "params": params, "host": host, "base_port": base_port, "gcs_port": gcs_port,
            "truth_log": None if truth_log is None else str(truth_log),
        }  # fmt: skip
        self._spawns = list(spawns)
        self._companions = list(companions)
        self._process: Any = None
        self._conn: Connection | None = None
        self._started: Started | None = None
        self.truth_rows: tuple[TruthRow, ...] = ()
        self.summaries: tuple[Any, ...] = ()
        self.skipped_time = 0.0
        self.cpu_fraction = 0.0
        self.state = "new"

    def __len__(self) -> int:
        return len(self._spawns)

    async def start(self) -> None:
        """Spawn the child and wait until its fleet steps (up to `START_TIMEOUT`).

        Raises:
            SimError: the child could not start its fleet (the reason is the child's error).
        """
        if self.state != "new":
            raise SimError(f"fleet process is {self.state}; a FleetProcess starts once")
        ctx = mp.get_context("spawn")  # no fork of the parent's threads (MAVSDK, zenoh)
        self._conn, child = ctx.Pipe()
        self._process = ctx.Process(
            target=_child,
            args=(self._spawns, self._options, self._companions,
                  logging.getLogger().getEffectiveLevel(), child),
            name="sim-fleet", daemon=True,
        )  # fmt: skip
        self._process.start()
        child.close()
        self.state = "starting"
        reply = await asyncio.to_thread(self._receive, START_TIMEOUT)
        if not isinstance(reply, Started):
            self._end("failed")
            raise SimError(f"the simulator process did not start: {_reason(reply)}")
        self._started = reply
        self.state = "running"

    @property
    def sim_time(self) -> float:
        """[s] The simulated time now (the child's fleet steps up to it in real time)."""
        if self._started is None:
            return 0.0
        return time.monotonic() - self._started.t0

    def address(self, i: int) -> tuple[str, int]:
        """The local (host, port) vehicle i sends from and listens on (after start)."""
        if self._started is None:
            raise SimError(f"vehicle {i} has no socket yet; call start() first")
        return self._started.addresses[i]

    def kill(self, i: int) -> None:
        """Vehicle i goes silent at once and freezes where it is (the lost vehicle)."""
        if not 0 <= i < len(self._spawns):
            raise SimError(f"vehicle {i} is not in the fleet of {len(self._spawns)}")
        self._send(Kill(i))

    async def stop(self) -> None:
        """Stop the child's fleet and collect its truth rows, skipped time and CPU load
        (`cpu_fraction`: CPU seconds per second while it stepped).

        Raises:
            SimError: the child did not send them within `STOP_TIMEOUT` (it is terminated),
                or its fleet had failed: the truth of the flight is lost or incomplete.
        """
        if self.state != "running":  # never started, a start cut short, or failed
            self._end("failed" if self.state == "failed" else "stopped")
            return
        self._send(Stop())
        reply = await asyncio.to_thread(self._receive, STOP_TIMEOUT)
        if not isinstance(reply, Stopped):
            self._end("failed")
            raise SimError(f"the simulator process did not stop cleanly ({_reason(reply)}): "
                           "the flight's truth rows are lost")
        self.truth_rows = reply.truth_rows
        self.summaries = reply.summaries
        self.skipped_time = reply.skipped_time
        started = self._started
        assert started is not None
        wall = max(time.monotonic() - started.t0, 1e-9)
        self.cpu_fraction = (reply.cpu_seconds - started.cpu_seconds) / wall
        self._end("stopped" if reply.state != "failed" else "failed")
        if reply.state == "failed":
            raise SimError("the simulator process's fleet stopped stepping during the flight "
                           "(its error is in the log): its truth rows end there")

    def _send(self, message: Kill | Stop) -> None:
        if self._conn is None:
            raise SimError(f"the simulator process is {self.state}; start it first")
        try:
            self._conn.send(message)
        except (OSError, ValueError) as e:
            logger.error("the simulator process is gone (%s): %r not delivered", e, message)

    def _receive(self, timeout: float) -> Started | Stopped | Crashed | str:
        """The child's next message, or why there is none."""
        assert self._conn is not None
        try:
            if not self._conn.poll(timeout):
                return f"no answer within {timeout:g} s"
            message: Started | Stopped | Crashed = self._conn.recv()
        except (EOFError, OSError) as e:
            return f"it exited (code {self._process.exitcode}, {type(e).__name__})"
        return message

    def _end(self, state: str) -> None:
        if self._process is not None:
            self._process.join(1.0)
            if self._process.is_alive():
                self._process.terminate()
                self._process.join(STOP_TIMEOUT)
            self._process = None
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        self.state = state


def _reason(reply: object) -> str:
    if isinstance(reply, Crashed):
        return reply.error
    return str(reply)


def _child(
    spawns: list[Spawn],
    options: dict[str, Any],
    companions: list[Callable[[], Companion]],
    level: int,
    conn: Connection,
) -> None:
    # The parent owns the child's life (Stop, or the pipe's end): a Ctrl-C at the terminal,
    # which reaches the whole process group, is the parent's to handle.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _name_process(PROCESS_NAME)
    logging.basicConfig(level=level, format=LOG_FORMAT)
    try:
        fleet = SimFleet(spawns, truth_memory=None, **options)
        asyncio.run(_serve(fleet, [make() for make in companions], conn))
    except Exception as e:  # told to the parent, which raises or logs it
        with contextlib.suppress(OSError):
            conn.send(Crashed(f"{type(e).__name__}: {e}"))


async def _serve(fleet: SimFleet, companions: list[Companion], conn: Connection) -> None:
    """Run `fleet` and its companions until `Stop` (or the parent's end of the pipe closes)."""
    async with contextlib.AsyncExitStack() as running:
        for companion in companions:
            await companion.start()
            running.push_async_callback(companion.stop)
        state = await _run_fleet(fleet, conn)
    summaries = tuple(companion.summary() for companion in companions)
    with contextlib.suppress(OSError):
        conn.send(Stopped(
            tuple(fleet.truth_rows), fleet.skipped_time, time.process_time(), state,
            summaries,
        ))  # fmt: skip


async def _run_fleet(fleet: SimFleet, conn: Connection) -> str:
    """Step `fleet` until `Stop` (or the parent's end of the pipe closes); its state before
    it stopped (running, or failed)."""
    loop = asyncio.get_running_loop()
    await fleet.start()
    addresses = tuple(fleet.address(i) for i in range(len(fleet)))
    conn.send(Started(addresses, loop.time() - fleet.sim_time, time.process_time()))
    inbox: asyncio.Queue[Kill | Stop] = asyncio.Queue()

    def readable() -> None:
        try:
            inbox.put_nowait(conn.recv())
        except (EOFError, OSError):  # the parent is gone: stop
            loop.remove_reader(conn.fileno())
            inbox.put_nowait(Stop())

    loop.add_reader(conn.fileno(), readable)
    try:
        while True:
            message = await inbox.get()
            if isinstance(message, Stop):
                break
            if isinstance(message, Kill):
                logger.warning("killing vehicle %d", message.index)
                fleet.kill(message.index)
    finally:
        with contextlib.suppress(ValueError, OSError):
            loop.remove_reader(conn.fileno())
        state = fleet.state
        await fleet.stop()
    return state
