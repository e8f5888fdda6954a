"""MAVLink telemetry logs (.tlog): what a vehicle sent, as QGroundControl and MAVProxy record it.

A .tlog is a sequence of records, each an 8-byte big-endian timestamp in [us] since the Unix
epoch followed by one raw MAVLink packet. `pymavlink.mavutil.mavlink_connection(path)` and
MAVExplorer read it. `TlogRecorder` listens on a UDP port (e.g. the simulator's second, GCS,
output) and writes every packet it receives; a datagram holding several packets is split.
"""

from __future__ import annotations

import asyncio
import logging
import struct
import time
from pathlib import Path
from typing import BinaryIO

logger = logging.getLogger(__name__)

_V1_MAGIC = 0xFE
_V2_MAGIC = 0xFD
_V2_SIGNED = 0x01


def split_packets(data: bytes) -> tuple[list[bytes], int]:
    """Split a datagram into whole MAVLink (v1 or v2) packets.

    Returns the packets and the number of bytes dropped (garbage or a truncated tail).
    """
    packets: list[bytes] = []
    dropped = 0
    i = 0
    n = len(data)
    while i < n:
        magic = data[i]
        if magic == _V2_MAGIC and i + 3 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & _V2_SIGNED else 0)
        elif magic == _V1_MAGIC and i + 2 <= n:
            size = 8 + data[i + 1]
        else:
            dropped += 1
            i += 1
            continue
        if i + size > n:
            dropped += n - i
            break
        packets.append(data[i : i + size])
        i += size
    return packets, dropped


def tlog_record(packet: bytes, t_us: int | None = None) -> bytes:
    """One .tlog record: timestamp [us since epoch] (now when None) + the packet."""
    if t_us is None:
        t_us = int(time.time() * 1e6)
    return struct.pack(">Q", t_us) + packet


class TlogWriter:
    """Appends MAVLink packets to a .tlog file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self.packets = 0
        self.dropped_bytes = 0

    def write_datagram(self, data: bytes, t_us: int | None = None) -> None:
        """Write every whole packet of a datagram; garbage is counted and dropped."""
        if self._file is None:
            return
        packets, dropped = split_packets(data)
        if dropped:
            self.dropped_bytes += dropped
            logger.debug("%s: dropped %d bytes that are not MAVLink", self.path.name, dropped)
        stamp = int(time.time() * 1e6) if t_us is None else t_us
        for packet in packets:
            self._file.write(tlog_record(packet, stamp))
        self.packets += len(packets)

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class _TlogProtocol(asyncio.DatagramProtocol):
    def __init__(self, writer: TlogWriter) -> None:
        self.writer = writer

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        try:
            self.writer.write_datagram(data)
        except Exception:  # a bad datagram must never stop the recorder
            logger.exception("%s: could not record a datagram", self.writer.path.name)

    def error_received(self, exc: Exception) -> None:
        logger.debug("%s: socket error %s", self.writer.path.name, exc)


class TlogRecorder:
    """Records every MAVLink packet arriving on UDP `host:port` to a .tlog file.

    Owns its socket; `stop()` closes it and the file.
    """

    def __init__(self, path: str | Path, port: int, host: str = "127.0.0.1") -> None:
        self.writer = TlogWriter(path)
        self.host = host
        self.port = port
        self._transport: asyncio.DatagramTransport | None = None

    @property
    def packets(self) -> int:
        return self.writer.packets

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _TlogProtocol(self.writer), local_addr=(self.host, self.port)
        )
        self._transport = transport
        logger.debug("recording %s:%d to %s", self.host, self.port, self.writer.path)

    async def stop(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        self.writer.close()

    async def __aenter__(self) -> TlogRecorder:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()
