"""MAVLink telemetry logs (.tlog): what a vehicle sent, as QGroundControl and MAVProxy record it.

A .tlog is a sequence of records, each an 8-byte big-endian timestamp in [us] since the Unix
epoch followed by one MAVLink packet; `pymavlink.mavutil.mavlink_connection(path)` and
MAVExplorer read it. Packets are parsed with pymavlink's codec before they are written, exactly
as pymavlink's own logger does (`mavfile.recv_msg` with `setup_logfile`): only messages whose
CRC checks out reach the file, each as its original bytes (`get_msgbuf()`), with the two low bits
of the timestamp cleared (pymavlink keeps its link id there). `TlogRecorder` listens on a UDP
port (e.g. the simulator's second, GCS, output, shared by every vehicle) and writes one file per
sender's system id.
"""

from __future__ import annotations

import asyncio
import logging
import os
import struct
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any, BinaryIO

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

logger = logging.getLogger(__name__)


class PacketParser:
    """pymavlink's MAVLink 2 codec, one datagram at a time: garbage, bad CRCs and a truncated
    tail are counted in `rejected` and dropped without touching the next datagram."""

    def __init__(self) -> None:
        self._mav = mavlink2.MAVLink(None)
        self._mav.robust_parsing = True
        self.rejected = 0

    def parse(self, data: bytes) -> list[Any]:
        """The valid messages of one datagram, in order."""
        mav = self._mav
        mav.buf = bytearray()  # a datagram never continues the previous one
        mav.buf_index = 0
        mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        try:
            messages = mav.parse_buffer(data) or []
        except mavlink2.MAVError:
            self.rejected += 1
            return []
        good = [m for m in messages if m.get_type() != "BAD_DATA"]
        self.rejected += len(messages) - len(good)
        if len(mav.buf) - mav.buf_index > 0:
            self.rejected += 1  # a truncated packet at the end
        return good


def timestamp_us(t: float | None = None) -> int:
    """A .tlog timestamp [us since the epoch] of time `t` [s] (now when None)."""
    return int((time.time() if t is None else t) * 1e6) & ~3


class TlogWriter:
    """Appends MAVLink messages (parsed by pymavlink) to a .tlog file."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self.packets = 0

    def write(self, message: Any, t_us: int | None = None) -> None:
        """Write one message, stamped `t_us` [us since the epoch] (now when None)."""
        if self._file is None:
            return
        stamp = timestamp_us() if t_us is None else t_us
        self._file.write(struct.pack(">Q", stamp) + bytes(message.get_msgbuf()))
        self.packets += 1

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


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
    """Records every valid MAVLink message arriving on UDP `host:port` to .tlog files.

    Args:
        paths: One file for everything, or a file per sender system id (messages of other
            system ids are counted in `foreign` and dropped).
        port: UDP port to listen on.
        host: Address to bind.

    Owns its socket; `stop()` closes it and the files. `rejected` counts what pymavlink's codec
    refused (garbage, bad CRCs, truncated packets).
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
        self._parser = PacketParser()
        self._transport: asyncio.DatagramTransport | None = None

    @property
    def rejected(self) -> int:
        return self._parser.rejected

    def packets(self, sysid: int | None = None) -> int:
        """Packets written (for one system id, or in total)."""
        if sysid is not None:
            return self.writers[sysid].packets if sysid in self.writers else 0
        return sum(w.packets for w in self.writers.values())

    def summary(self) -> dict[int | None, int]:
        """Packets written per system id (None: the single file)."""
        return {sysid: w.packets for sysid, w in self.writers.items()}

    def record(self, data: bytes) -> None:
        """Write the valid messages of one datagram, each to its sender's file."""
        stamp = timestamp_us()
        single = self.writers.get(None)
        for message in self._parser.parse(data):
            writer = single or self.writers.get(message.get_srcSystem())
            if writer is None:
                self.foreign += 1
                continue
            writer.write(message, stamp)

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
