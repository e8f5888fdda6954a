"""Helpers shared by the sim tests: free UDP ports, polling with a timeout, a raw MAVLink client.

A plain module the tests import (`from conftest_sim import RawClient`), found because pytest
puts this directory on `sys.path` for test modules outside a package; the project itself is
installed (editable) by `make`, so nothing here touches `sys.path`. MAVLink 2 is set for every
test by `conftest.py`.
"""

from __future__ import annotations

import asyncio
import os
import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
"""The repository root (config/, the scenarios)."""

_next_port = 20000 + (os.getpid() * 37) % 20000


def free_base_port(count: int = 1) -> int:
    """A base port with ``count`` consecutive UDP ports free on 127.0.0.1 (and 10 spare)."""
    global _next_port
    for _ in range(500):
        base = _next_port
        _next_port += count + 10
        if _next_port > 60000:
            _next_port = 20000
        socks = []
        try:
            for p in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", p))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free UDP port range on 127.0.0.1")


async def wait_for(
    predicate: Callable[[], Any], timeout: float, interval: float = 0.02, what: str = "condition"
) -> Any:
    """Poll ``predicate`` until it returns a truthy value, at most ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        await asyncio.sleep(interval)


class RawClient(asyncio.DatagramProtocol):
    """A minimal asyncio MAVLink client (pymavlink codec) for loopback tests.

    Bind it on a vehicle's client port (``bind=("127.0.0.1", base_port + i)``, like udpin) to
    receive its telemetry, or on an ephemeral port and ``send_raw`` to a vehicle's own socket.
    Every decoded message is kept with its arrival time (bounded).
    """

    def __init__(self, system_id: int = 255, component_id: int = 190) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        self.mavlink = mavlink
        self.mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self.transport: asyncio.DatagramTransport | None = None
        self.messages: list[tuple[float, Any]] = []
        self.counts: dict[str, int] = {}
        self.peer: tuple[str, int] | None = None

    @classmethod
    async def open(cls, bind: tuple[str, int] = ("127.0.0.1", 0)) -> RawClient:
        loop = asyncio.get_running_loop()
        client = cls()
        await loop.create_datagram_endpoint(lambda: client, local_addr=bind)
        return client

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.peer = addr
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:
            return
        now = time.monotonic()
        for m in msgs:
            name = m.get_type()
            self.counts[name] = self.counts.get(name, 0) + 1
            if name in ("LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION",
                        "GLOBAL_POSITION_INT"):
                if len(self.messages) > 20000:
                    del self.messages[:5000]
            self.messages.append((now, m))

    def send(self, msg: Any, addr: tuple[str, int] | None = None) -> None:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.send_raw(data, addr)

    def send_raw(self, data: bytes, addr: tuple[str, int] | None = None) -> None:
        target = addr or self.peer
        assert self.transport is not None and target is not None
        self.transport.sendto(data, target)

    def of_type(self, name: str, since: float = 0.0) -> list[Any]:
        return [m for t, m in self.messages if t >= since and m.get_type() == name]

    async def wait_message(
        self, name: str, timeout: float, since: float | None = None,
        match: Callable[[Any], bool] | None = None,
    ) -> Any:
        """The first message of type ``name`` after ``since`` (default: now) matching ``match``."""
        start = time.monotonic() if since is None else since
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for t, m in self.messages:
                if t >= start and m.get_type() == name and (match is None or match(m)):
                    return m
            await asyncio.sleep(0.01)
        raise AssertionError(f"no {name} within {timeout} s")

    async def command(
        self, target: int, command: int, *params: float, addr: tuple[str, int] | None = None,
        timeout: float = 2.0,
    ) -> int:
        """Send COMMAND_LONG and return the COMMAND_ACK result."""
        p = list(params) + [0.0] * (7 - len(params))
        since = time.monotonic()
        self.send(self.mav.command_long_encode(target, 1, command, 0, *p), addr)
        ack = await self.wait_message(
            "COMMAND_ACK", timeout, since=since, match=lambda m: m.command == command
        )
        return int(ack.result)

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
