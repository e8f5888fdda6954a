"""What the station and its streamer process tell each other, and how it is framed.

One AF_UNIX stream socket carries length-prefixed pickles both ways (`Channel`): asyncio
streams, whose writes never block (a stalled reader's backlog waits in the writer's buffer),
so a frozen station never stalls the streamer. Telemetry does not go this way: it is on the
shared telemetry board (`gcs.streaming.board`).

To the streamer: `Call` (a session method, answered by `Result`), `Book` (a plan book change),
`Start` (station time 0), `Streams` (start or stop the setpoints), `Restart` (a vehicle streamed
again after an operator's hold), `Shutdown`.
To the station: `Ready`, `Result`, `StateChanged` (a session's state, every change, in order:
the streamer's sessions are the authority, the station's copies follow), `Records` (setpoints
sent, for the station's log), `Stalled` (its loop watchdog released the streams).
"""

from __future__ import annotations

import asyncio
import pickle
import struct
from dataclasses import dataclass
from typing import Any

from gcs.streaming.plan_book import BookChange

_LENGTH = struct.Struct("<I")


@dataclass(frozen=True)
class Call:
    """Run session `vehicle`'s `method(*args)`; `Result` answers `call_id` (0: no answer)."""

    call_id: int
    vehicle: int
    method: str
    args: tuple[Any, ...] = ()


@dataclass(frozen=True)
class Result:
    """The answer to `call_id`: `value`, or `error` (the exception, or its text when it does
    not pickle)."""

    call_id: int
    value: Any = None
    error: BaseException | str | None = None


@dataclass(frozen=True)
class Book:
    change: BookChange


@dataclass(frozen=True)
class Start:
    """Station time 0 is `time.monotonic()` = `t_start` [s]."""

    t_start: float


@dataclass(frozen=True)
class Streams:
    on: bool


@dataclass(frozen=True)
class Restart:
    vehicle: int


@dataclass(frozen=True)
class Shutdown:
    pass


@dataclass(frozen=True)
class Ready:
    pass


@dataclass(frozen=True)
class StateChanged:
    vehicle: int
    state: str  # LinkState value
    reason: str = ""


@dataclass(frozen=True)
class Records:
    """Setpoints sent since the last `Records`: per vehicle (t [s], acceleration (3,) [m/s^2],
    latency [s], offset from its plan (3,) [m]) rows, the count beyond the tracking margin,
    the hover thrusts now, the streamer loop's longest pause so far [s] and the streamer
    process's CPU time [s]."""

    rows: tuple[tuple[tuple[float, ...], ...], ...]
    beyond: int
    hover: tuple[float, ...]
    longest_gap: float
    cpu_seconds: float = 0.0


@dataclass(frozen=True)
class Stalled:
    silence: float


class Channel:
    """Length-prefixed pickles over an asyncio stream pair."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.reader = reader
        self.writer = writer

    def send(self, message: object) -> None:
        """Queue `message` (never blocks; a closed channel drops it)."""
        if self.writer.is_closing():
            return
        data = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
        self.writer.write(_LENGTH.pack(len(data)) + data)

    async def receive(self) -> object:
        """The next message. Raises asyncio.IncompleteReadError at the end."""
        (size,) = _LENGTH.unpack(await self.reader.readexactly(_LENGTH.size))
        return pickle.loads(await self.reader.readexactly(size))

    def close(self) -> None:
        self.writer.close()


def picklable_error(error: BaseException) -> BaseException | str:
    """`error` if it survives a pickle round trip, else its text."""
    try:
        pickle.loads(pickle.dumps(error))
    except Exception:
        return f"{type(error).__name__}: {error}"
    return error
