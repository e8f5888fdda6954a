"""MAVLink telemetry logs (.tlog): what a vehicle sent, as QGroundControl and MAVProxy record it.

A .tlog is a sequence of records, each an 8-byte big-endian timestamp in [us] since the Unix
epoch followed by one raw MAVLink packet. `pymavlink.mavutil.mavlink_connection(path)` and
MAVExplorer read it. `TlogRecorder` listens on a UDP port (e.g. the simulator's second, GCS,
output, shared by every vehicle) and writes every packet it receives, one file per sender's
system id; a datagram holding several packets is split, bytes that are not MAVLink are dropped.
"""

from __future__ import annotations

import asyncio
import logging
import struct
import time
from collections.abc import Mapping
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
            self.write_packet(packet, stamp)

    def write_packet(self, packet: bytes, t_us: int | None = None) -> None:
        """Write one whole packet."""
        if self._file is None:
            return
        self._file.write(tlog_record(packet, t_us))
        self.packets += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


def packet_system_id(packet: bytes) -> int:
    """The sender's system id of a whole MAVLink v1 or v2 packet."""
    return packet[5] if packet[0] == _V2_MAGIC else packet[3]


class _TlogProtocol(asyncio.DatagramProtocol):
    def __init__(self, recorder: TlogRecorder) -> None:
        self.recorder = recorder

    def datagram_received(self, data: bytes, addr: tuple[str | object, int]) -> None:
        try:
            self.recorder.record(data)
        except Exception:  # a bad datagram must never stop the recorder
            logger.exception("could not record a datagram from %s", addr)

    def error_received(self, exc: Exception) -> None:
        logger.debug("tlog socket error %s", exc)


class TlogRecorder:
    """Records every MAVLink packet arriving on UDP `host:port` to .tlog files.

    Args:
        paths: One file for everything, or a file per sender system id (packets of other
            system ids are counted in `foreign` and dropped).
        port: UDP port to listen on.
        host: Address to bind.

    Owns its socket; `stop()` closes it and the files.
    """

    def __init__(
        self, paths: str | Path | Mapping[int, str | Path], port: int, host: str = "127.0.0.1"
    ) -> None:
        if isinstance(paths, Mapping):
            self.writers: dict[int | None, TlogWriter] = {
                sysid: TlogWriter(path) for sysid, path in paths.items()
            }
        else:
            self.writers = {None: TlogWriter(paths)}
        self.host = host
        self.port = port
        self.foreign = 0
        self.dropped_bytes = 0
        self._transport: asyncio.DatagramTransport | None = None

    def packets(self, sysid: int | None = None) -> int:
        """Packets written (for one system id, or in total)."""
        if sysid is not None:
            return self.writers[sysid].packets if sysid in self.writers else 0
        return sum(w.packets for w in self.writers.values())

    def record(self, data: bytes) -> None:
        """Write the whole packets of one datagram, each to its sender's file."""
        stamp = int(time.time() * 1e6)
        packets, dropped = split_packets(data)
        self.dropped_bytes += dropped
        single = self.writers.get(None)
        for packet in packets:
            writer = single or self.writers.get(packet_system_id(packet))
            if writer is None:
                self.foreign += 1
                continue
            writer.write_packet(packet, stamp)

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _TlogProtocol(self), local_addr=(self.host, self.port)
        )
        self._transport = transport
        logger.debug("recording MAVLink from %s:%d", self.host, self.port)

    async def stop(self) -> None:
        if self._transport is not None:
            self._transport.close()
            self._transport = None
        for writer in self.writers.values():
            writer.close()

    async def __aenter__(self) -> TlogRecorder:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.stop()
