"""The streamer process's side: the vehicle links, the setpoint streamer and the commands the
station sends (`gcs.streaming.process` starts it; `main` is its entry point).

It owns every vehicle's MAVLink link (only one process can own a vehicle's UDP port), so it
also carries out the station's session commands (connect, arm, takeoff, offboard, hold, land,
resume) and reports every session state change back. If the station goes away (its end of
the socket closes: killed, crashed), the vehicles fly their committed plans to rest, are put
in hold, and the process ends. It never waits on the station: what it sends is queued.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import signal
import socket
import time
from collections.abc import Sequence
from multiprocessing.connection import Connection
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.config.station import StationConfig
from gcs.config.vehicles import VehicleConfig
from gcs.streaming.board import TelemetryBoard
from gcs.streaming.host import build_streamer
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
    picklable_error,
)
from gcs.streaming.plan_book import PlanBook
from gcs.streaming.streamer import Streamer
from gcs.vehicles.link import VehicleLink
from gcs.vehicles.session import LinkState
from gcs.vehicles.sessions import MavsdkSessions

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

LOG_FORMAT = "%(asctime)s %(levelname)s %(name)s [streamer]: %(message)s"
PROCESS_NAME = "swarm-streamer"
"""The child's name in ps, top and /proc/PID/comm (Linux)."""
RECORDS_PERIOD = 0.2
"""[s] The setpoints sent go back to the station this often."""
ORPHAN_HOLD_WAIT = 10.0
"""[s] Without a station, the committed plans are flown at most this long before the hold."""
SYNC_METHODS = ("release", "end", "set_state")
"""Session methods that are not coroutines: run at once, in the order they came."""
ASYNC_METHODS = ("connect", "arm", "takeoff", "start_offboard", "hold", "land", "stop", "resume")


class BufferedRecords:
    """`SetpointRecords` kept until the next `Records` message."""

    def __init__(self, size: int) -> None:
        self.rows: list[list[tuple[float, ...]]] = [[] for _ in range(size)]
        self.beyond = 0

    def add(self, i: int, t: float, acceleration: Array, offset: Array, beyond: bool,
            latency: float) -> None:
        a, o = acceleration, offset
        self.rows[i].append((t, float(a[0]), float(a[1]), float(a[2]), latency, float(o[0]),
                             float(o[1]), float(o[2])))
        self.beyond += int(beyond)

    def drain(self, streamer: Streamer) -> Records:
        rows = tuple(tuple(r) for r in self.rows)
        for r in self.rows:
            r.clear()
        beyond, self.beyond = self.beyond, 0
        hover = tuple(h.value for h in streamer.hover)
        return Records(rows, beyond, hover, streamer.longest_gap, time.process_time())


def main(
    config: StationConfig,
    vehicles: Sequence[VehicleConfig],
    board_path: str,
    conn: Connection,
    level: int,
    formatter: logging.Formatter | None = None,
) -> None:
    """Entry point of the spawned process; it logs at `level` with the station's `formatter`
    (None: `LOG_FORMAT`)."""
    # the station owns this process's life (Shutdown, or the socket's end): a Ctrl-C at the
    # terminal reaches the whole process group and is the station's to handle
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    name_process(PROCESS_NAME)
    if formatter is None:
        logging.basicConfig(level=level, format=LOG_FORMAT)
    else:
        handler = logging.StreamHandler()
        handler.setFormatter(formatter)
        logging.basicConfig(level=level, handlers=[handler])
    sock = socket.socket(fileno=os.dup(conn.fileno()))
    conn.close()
    asyncio.run(_serve(config, list(vehicles), board_path, sock))


def name_process(name: str) -> None:
    """Name this process (`prctl(PR_SET_NAME)`, Linux; elsewhere nothing)."""
    try:
        import ctypes

        ctypes.CDLL(None).prctl(15, name.encode()[:15], 0, 0, 0)  # 15: PR_SET_NAME
    except (OSError, AttributeError):
        pass


async def _serve(
    config: StationConfig, vehicles: list[VehicleConfig], board_path: str, sock: socket.socket
) -> None:
    reader, writer = await asyncio.open_unix_connection(sock=sock)
    channel = Channel(reader, writer)
    loop = asyncio.get_running_loop()
    factory = MavsdkSessions(config)
    links: list[VehicleLink] = []
    for i, vehicle in enumerate(vehicles):
        link = factory.create(i, vehicle, time.monotonic)
        link.on_state = _reporter(channel, i)
        links.append(link)
    board = TelemetryBoard(len(vehicles), name=board_path)
    book = PlanBook(len(vehicles))
    records = BufferedRecords(len(vehicles))

    def stalled(silence: float) -> None:  # the watchdog's thread
        loop.call_soon_threadsafe(channel.send, Stalled(silence))

    streamer = build_streamer(
        links, vehicles, config, book, board, records, time.monotonic, stalled
    )
    streamer.run()
    flusher = asyncio.create_task(_flush(channel, records, streamer), name="records")
    calls: set[asyncio.Task[None]] = set()
    channel.send(Ready())
    orphaned = False
    try:
        while True:
            try:
                message = await channel.receive()
            except (asyncio.IncompleteReadError, ConnectionError):
                orphaned = True
                break
            if isinstance(message, Shutdown):
                break
            _handle(message, links, book, streamer, channel, calls)
    finally:
        if orphaned:
            await _orphaned(links, book, streamer)
        for task in calls:
            task.cancel()
        await asyncio.gather(*calls, return_exceptions=True)
        await streamer.stop()
        flusher.cancel()
        await asyncio.gather(flusher, return_exceptions=True)
        await asyncio.gather(*(link.stop() for link in links), return_exceptions=True)
        factory.close()
        with contextlib.suppress(Exception):
            channel.send(records.drain(streamer))
            await writer.drain()
        channel.close()
        board.close()


def _reporter(channel: Channel, i: int) -> Any:
    def report(state: LinkState, reason: str) -> None:
        channel.send(StateChanged(i, state.value, reason))

    return report


def _handle(
    message: object,
    links: list[VehicleLink],
    book: PlanBook,
    streamer: Streamer,
    channel: Channel,
    calls: set[asyncio.Task[None]],
) -> None:
    if isinstance(message, Book):
        book.apply(message.change, streamer.time())
    elif isinstance(message, Start):
        streamer.t_start = message.t_start
    elif isinstance(message, Streams):
        if message.on:
            streamer.start_streams()
        else:
            streamer.streaming = False
            if streamer.watchdog is not None:
                streamer.watchdog.stop()
    elif isinstance(message, Restart):
        streamer.restart(message.vehicle)
    elif isinstance(message, Call):
        if message.method in SYNC_METHODS:
            _call_now(links[message.vehicle], message, channel)
        elif message.method in ASYNC_METHODS:
            task = asyncio.create_task(_call(links[message.vehicle], message, channel))
            calls.add(task)
            task.add_done_callback(calls.discard)
        else:
            channel.send(Result(message.call_id, error=f"no session method {message.method!r}"))
    else:
        logger.error("unknown message from the station: %r", message)


def _call_now(link: VehicleLink, call: Call, channel: Channel) -> None:
    try:
        if call.method == "set_state":
            state, reason = call.args
            link.set_state(LinkState(state), reason)
        else:
            getattr(link, call.method)(*call.args)
    except Exception as e:
        logger.exception("vehicle %d: %s failed", link.index, call.method)
        if call.call_id:
            channel.send(Result(call.call_id, error=picklable_error(e)))
        return
    if call.call_id:
        channel.send(Result(call.call_id))


async def _call(link: VehicleLink, call: Call, channel: Channel) -> None:
    try:
        value = await getattr(link, call.method)(*call.args)
        if call.method == "connect":
            value = {
                "autopilot": link.autopilot.name, "braking": link.braking,
                "loss_timeout": link.loss_timeout,
            }
    except asyncio.CancelledError:
        channel.send(Result(call.call_id, error="cancelled: the streamer process is stopping"))
        raise
    except Exception as e:
        channel.send(Result(call.call_id, error=picklable_error(e)))
        return
    channel.send(Result(call.call_id, value))


async def _flush(channel: Channel, records: BufferedRecords, streamer: Streamer) -> None:
    while True:
        await asyncio.sleep(RECORDS_PERIOD)
        channel.send(records.drain(streamer))


async def _orphaned(links: list[VehicleLink], book: PlanBook, streamer: Streamer) -> None:
    """The station is gone: fly the committed plans to their end (rest), then hold."""
    ends = [p.t_end for p in (book.flown(i) for i in range(len(links))) if p is not None]
    wait = max(ends, default=streamer.time()) - streamer.time()
    wait = min(max(wait, 0.0), ORPHAN_HOLD_WAIT) if math.isfinite(wait) else 0.0
    logger.error(
        "the station is gone: flying the committed plans to rest (%.1f s), then holding", wait
    )
    await asyncio.sleep(wait)
    await streamer.stop_streams()
    flown = [link for link in links if link.state in (LinkState.OFFBOARD, LinkState.STREAMING)]
    for link in flown:
        link.end()
    results = await asyncio.gather(*(link.hold() for link in flown), return_exceptions=True)
    for link, outcome in zip(flown, results):
        if isinstance(outcome, BaseException):
            logger.error("vehicle %d: hold without a station failed: %s", link.index, outcome)
