"""The setpoint streamer in a process of its own, as the station sees it: a `SessionFactory`
whose sessions are proxies (`RemoteSession`) of the vehicle links the child owns, and the
`StreamHost` the station tells its plans.

Why a process: SIGSTOP, a swapping or sleeping laptop, a long GC pause or a blocked event loop
stop every thread of the station's process, MAVSDK's included, and then every vehicle's
offboard-loss failsafe fires at once, where the fleet is densest. The child
(`gcs.streaming.child`) holds the vehicle links, its copy of the committed plans and the
setpoint loop, so a frozen station leaves every vehicle on its committed plan (the ADMM plan,
then its braking tail, then rest); only the loss of the child itself or of the radio falls
to the vehicles' own failsafe. Telemetry comes back on the shared board
(`gcs.streaming.board`); commands, plan changes, state changes and setpoint records go over
one socket (`gcs.streaming.messages`).

The same child, with one vehicle, is what a companion computer would run beside its planner
agent (the onboard mode): it takes plans and commands from whoever holds its socket.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
import multiprocessing as mp
import os
import pickle
import signal
import socket
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.config.station import StationConfig
from gcs.config.vehicles import VehicleConfig
from gcs.exceptions import GcsError
from gcs.streaming import child
from gcs.streaming.board import TelemetryBoard
from gcs.streaming.host import SetpointLog, log_setpoint
from gcs.streaming.messages import (
    Book,
    Call,
    Channel,
    Ready,
    Records,
    Restart,
    Result,
    Shutdown,
    Stalled,
    Start,
    StateChanged,
    Streams,
)
from gcs.streaming.plan_book import BookChange
from gcs.vehicles.autopilots.braking import FailsafeBraking
from gcs.vehicles.session import FLOWN_STATES, LinkState, Telemetry

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

START_TIMEOUT = 60.0
"""[s] for the child to import MAVSDK and say it is ready."""
STOP_TIMEOUT = 15.0
"""[s] for the child to stop its links and exit after Shutdown."""
PUBLISHED_POLL = 0.005
PUBLISHED_POLLS = 400
"""Polls of the board, `PUBLISHED_POLL` [s] apart, for the child's next tick (2 s: a loaded
machine; its loop ticks at the setpoint rate)."""


class StreamerError(GcsError):
    """The streamer process could not start, or is gone."""


class StreamerProcess:
    """The vehicle links and the setpoint streams in a spawned child process.

    Args:
        config: The station's settings (the child builds the links and the streamer with them).
        log: The station's log: setpoint records and stalls go there.
    """

    def __init__(self, config: StationConfig, log: SetpointLog) -> None:
        self.config = config
        self.log = log
        self.vehicles: list[VehicleConfig] = []
        self.sessions: list[RemoteSession] = []
        self.board = TelemetryBoard(0)  # until started: no vehicle yet
        self._process: Any = None
        self._channel: Channel | None = None
        self._reader: asyncio.Task[None] | None = None
        self._starting: asyncio.Future[None] | None = None
        self._calls: dict[int, asyncio.Future[Any]] = {}
        self._ids = itertools.count(1)
        self._hover: list[float] = []
        self._longest = 0.0
        self._cpu = 0.0
        self.exitcode: int | None = None

    # --- SessionFactory -------------------------------------------------------------------

    def create(
        self, index: int, vehicle: VehicleConfig, clock: Callable[[], float]
    ) -> RemoteSession:
        if self._process is not None:
            raise StreamerError("vehicles are added before the streamer process starts")
        self.vehicles.append(vehicle)
        session = RemoteSession(self, index)
        self.sessions.append(session)
        return session

    def close(self) -> None:
        """Kill a child that is still there (after `stop`, nothing is left to do)."""
        if self._process is not None and self._process.is_alive():
            self._process.kill()
            self._process.join(STOP_TIMEOUT)
        self.board.close()

    # --- life -----------------------------------------------------------------------------

    async def start(self) -> None:
        """Spawn the child (once; every session's `connect` awaits it).

        Raises:
            StreamerError: it did not say it is ready within `START_TIMEOUT`.
        """
        if self._starting is None:
            self._starting = asyncio.ensure_future(self._start())
        await asyncio.shield(self._starting)

    async def _start(self) -> None:
        self.board = TelemetryBoard(len(self.vehicles), shared=True)
        self._hover = [v.hover_thrust for v in self.vehicles]
        ctx = mp.get_context("spawn")  # no fork of this process's threads (MAVSDK, zenoh)
        ours, theirs = ctx.Pipe(duplex=True)  # a socketpair: both ends speak `Channel`
        level = logging.getLogger().getEffectiveLevel()
        formatter = _child_formatter()
        self._process = ctx.Process(
            target=child.main, name="setpoint-streamer", daemon=True,
            args=(self.config, self.vehicles, self.board.name, theirs, level, formatter),
        )  # fmt: skip
        # A Ctrl-C reaches the whole process group, and the station stops the child itself:
        # the child inherits SIGINT blocked (the mask survives exec) until it ignores it, so a
        # Ctrl-C while it imports cannot kill it half way; blocked, not ignored, here, so a
        # Ctrl-C during the start still reaches the station (ignored, it was lost)
        previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        try:
            self._process.start()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)
        theirs.close()
        sock = socket.socket(fileno=os.dup(ours.fileno()))
        ours.close()
        reader, writer = await asyncio.open_unix_connection(sock=sock)
        self._channel = Channel(reader, writer)
        try:
            ready = await asyncio.wait_for(self._channel.receive(), START_TIMEOUT)
        except (TimeoutError, asyncio.IncompleteReadError) as e:
            raise StreamerError(
                f"the setpoint streamer process did not start (exit code "
                f"{self._process.exitcode}); its error is in the log above"
            ) from e
        if not isinstance(ready, Ready):
            raise StreamerError(f"the setpoint streamer process said {ready!r}, not Ready")
        self._reader = asyncio.create_task(self._read(), name="streamer-reader")
        logger.info("setpoint streamer process %d runs the %d vehicle links",
                    self._process.pid, len(self.vehicles))  # fmt: skip

    @property
    def pid(self) -> int | None:
        return None if self._process is None else int(self._process.pid)

    async def stop(self) -> None:
        """Shutdown the child (its links stop) and wait for it."""
        if self._starting is not None and not self._starting.done():
            self._starting.cancel()
            await asyncio.gather(self._starting, return_exceptions=True)
        if self._channel is not None:
            self._channel.send(Shutdown())
        if self._process is not None:
            process = self._process
            await asyncio.to_thread(process.join, STOP_TIMEOUT)
            if process.is_alive():
                logger.error("the setpoint streamer process did not stop: killing it")
                process.kill()
                await asyncio.to_thread(process.join, STOP_TIMEOUT)
            self.exitcode = process.exitcode
        if self._reader is not None:
            await asyncio.gather(self._reader, return_exceptions=True)  # ends at EOF
            self._reader = None
        if self._channel is not None:
            self._channel.close()
            self._channel = None

    # --- talking to the child -------------------------------------------------------------

    async def call(self, i: int, method: str, *args: Any) -> Any:
        """Session i's `method(*args)` in the child, its value (or its exception, raised)."""
        channel = self._channel
        if channel is None or self._reader is None or self._reader.done():
            raise StreamerError("the setpoint streamer process is not running")
        call_id = next(self._ids)
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._calls[call_id] = future
        channel.send(Call(call_id, i, method, args))
        return await future

    def tell(self, i: int, method: str, *args: Any) -> None:
        """Session i's `method(*args)` in the child, unanswered (in order with the rest)."""
        if self._channel is not None:
            self._channel.send(Call(0, i, method, args))

    async def _read(self) -> None:
        assert self._channel is not None
        try:
            while True:
                self._dispatch(await self._channel.receive())
        except (asyncio.IncompleteReadError, ConnectionError):
            pass
        finally:
            code = None if self._process is None else self._process.exitcode
            if self._process is not None and self._process.is_alive() is False and code != 0:
                logger.error(
                    "the setpoint streamer process exited (code %s): no vehicle gets setpoints "
                    "any more, each one's own failsafe brakes", code,
                )  # fmt: skip
            for future in self._calls.values():
                if not future.done():
                    future.set_exception(StreamerError(
                        f"the setpoint streamer process is gone (exit code {code})"
                    ))  # fmt: skip
            self._calls.clear()

    def _dispatch(self, message: object) -> None:
        if isinstance(message, Result):
            future = self._calls.pop(message.call_id, None)
            if future is None or future.done():
                return
            error = message.error
            if error is None:
                future.set_result(message.value)
            elif isinstance(error, BaseException):
                future.set_exception(error)
            else:
                future.set_exception(GcsError(error))
        elif isinstance(message, StateChanged):
            self.sessions[message.vehicle].state = LinkState(message.state)
        elif isinstance(message, Records):
            self._merge(message)
        elif isinstance(message, Stalled):
            self.log.stalls += 1
        else:
            logger.error("unknown message from the setpoint streamer: %r", message)

    def _merge(self, records: Records) -> None:
        log = self.log
        for i, rows in enumerate(records.rows):
            for t, ax, ay, az, latency, ox, oy, oz in rows:
                log_setpoint(log, i, t, (ax, ay, az), (ox, oy, oz), latency)
        log.beyond_tracking_margin += records.beyond
        self._hover = list(records.hover)
        self._longest = max(self._longest, records.longest_gap)
        self._cpu = max(self._cpu, records.cpu_seconds)

    # --- StreamHost -----------------------------------------------------------------------

    def on_book_change(self, change: BookChange) -> None:
        if self._channel is not None:
            self._channel.send(Book(change))

    def state_of(self, i: int) -> tuple[Array, Array]:
        if i >= self.board.size:
            return np.full(3, math.nan), np.full(3, math.nan)
        return self.board.fleet_state(i)

    def run(self) -> None:
        return None  # the child's loop runs from its start

    def set_start(self, t_start: float) -> None:
        if self._channel is not None:
            self._channel.send(Start(t_start))

    def start_streams(self) -> None:
        if self._channel is not None:
            self._channel.send(Streams(True))

    def restart(self, i: int) -> None:
        if self._channel is not None:
            self._channel.send(Restart(i))

    async def stop_streams(self) -> None:
        if self._channel is not None:
            self._channel.send(Streams(False))

    async def published(self) -> None:
        # the child publishes every vehicle's row at each tick: one tick after now will do
        now = time.monotonic()
        for _ in range(PUBLISHED_POLLS):
            if float(self.board.header["tick"][0]) > now:
                return
            await asyncio.sleep(PUBLISHED_POLL)
        raise StreamerError(f"the streamer process published no state for "
                            f"{PUBLISHED_POLLS * PUBLISHED_POLL:.1f} s")

    def hover_thrusts(self) -> list[float]:
        return list(self._hover) or [v.hover_thrust for v in self.vehicles]

    def longest_stall(self) -> float:
        return self._longest

    def cpu_seconds(self) -> float:
        return self._cpu


class RemoteSession:
    """A `VehicleSession` whose link is in the streamer process.

    Its `state` follows the child's (every change is reported, in order); a state set here is
    set there too. Its `telemetry` is read from the shared board. It sends no setpoint itself:
    the streamer does.
    """

    def __init__(self, host: StreamerProcess, index: int) -> None:
        self.host = host
        self.index = index
        self.state = LinkState.IDLE
        self.autopilot_name = "unknown"
        self.braking: FailsafeBraking | None = None
        self.loss_timeout: float | None = None

    def __repr__(self) -> str:
        return f"RemoteSession({self.index}, state={self.state.value})"

    @property
    def telemetry(self) -> Telemetry:
        if self.index >= self.host.board.size:
            return Telemetry()
        return self.host.board.telemetry(self.index)

    def set_state(self, state: LinkState, reason: str = "") -> None:
        if state is not self.state:
            self.state = state
            self.host.tell(self.index, "set_state", state.value, reason)

    async def connect(self) -> None:
        await self.host.start()
        info = await self.host.call(self.index, "connect")
        self.autopilot_name = str(info.get("autopilot", "unknown"))
        self.braking = info.get("braking")
        self.loss_timeout = info.get("loss_timeout")

    async def arm(self) -> None:
        await self.host.call(self.index, "arm")

    async def takeoff(self, altitude: float) -> None:
        await self.host.call(self.index, "takeoff", altitude)

    def send_attitude(self, roll: float, pitch: float, yaw: float, thrust: float) -> bool:
        return False  # the streamer process sends the setpoints

    def keepalive(self, now: float) -> None:
        return None  # the streamer process's links keep themselves alive

    async def start_offboard(self) -> None:
        await self.host.call(self.index, "start_offboard")

    def release(self, reason: str) -> None:
        self.host.tell(self.index, "release", reason)

    async def resume(self) -> None:
        await self.host.call(self.index, "resume")

    def end(self) -> None:
        if self.state in FLOWN_STATES:
            self.state = LinkState.ENDING
            self.host.tell(self.index, "end")

    async def hold(self) -> None:
        await self.host.call(self.index, "hold")

    async def land(self) -> None:
        await self.host.call(self.index, "land")

    async def stop(self) -> None:
        if self.host._channel is not None and self.state is not LinkState.STOPPED:
            try:
                await self.host.call(self.index, "stop")
            except GcsError as e:
                logger.debug("vehicle %d: stop in the streamer process: %s", self.index, e)
        self.state = LinkState.STOPPED


def _child_formatter() -> logging.Formatter | None:
    """The formatter of this process's first root handler if it travels to the child (serve's
    JSON lines, so the child's lines go to the same stderr in the same form); None otherwise
    (a formatter that holds a stream, as a test runner's may), and the child uses its own."""
    for handler in logging.getLogger().handlers:
        if handler.formatter is not None:
            try:
                pickle.dumps(handler.formatter)
            except Exception:  # noqa: BLE001 - whatever stops it pickling, the child's own
                return None
            return handler.formatter
    return None
