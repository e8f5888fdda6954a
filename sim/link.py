"""One vehicle's MAVLink 2 link over UDP: the pymavlink codec on an asyncio datagram endpoint.

Every datagram is decoded on its own: garbage, bad CRCs and truncated frames are logged and
dropped without touching the next datagram. The link sends each packet to its fixed
destinations (the client port, optionally a GCS port) and to every peer it has heard valid
MAVLink from, so a client that replies from another port still gets answers.
"""

from __future__ import annotations

import asyncio
import logging
import os
from collections.abc import Callable
from typing import Any, cast

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from flightmath.log_throttle import Throttle  # noqa: E402

logger = logging.getLogger(__name__)

BAD_PACKET_LOG_PERIOD = 5.0
"""[s] A kind of bad packet from one address is logged at most once per this."""

Address = tuple[str, int]

MAX_PEERS = 8
"""Largest number of learned reply addresses kept per link."""


class MavlinkLink(asyncio.DatagramProtocol):
    """Codec plus UDP socket for one MAVLink system.

    Args:
        system_id: Our MAVLink system id.
        component_id: Our MAVLink component id.
        destinations: Addresses every packet is sent to.
        on_message: Called with each decoded message and the address it came from.
    """

    def __init__(
        self,
        system_id: int,
        component_id: int,
        destinations: list[Address],
        on_message: Callable[[Any, Address], None],
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.destinations = list(dict.fromkeys(destinations))
        self.peers: list[Address] = []
        self.on_message = on_message
        self.encoder = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._decoder = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._decoder.robust_parsing = True
        self.transport: asyncio.DatagramTransport | None = None
        self.enabled = True
        self.rx_packets = 0
        self.rx_errors = 0
        # bad packets are counted each and logged once per kind and period
        self._throttle = Throttle(logger, BAD_PACKET_LOG_PERIOD)
        self.tx_packets = 0

    # asyncio.DatagramProtocol -------------------------------------------------------------
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def connection_lost(self, exc: Exception | None) -> None:
        self.transport = None

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable while no client listens: expected, not an error of ours.
        logger.debug("sysid %s: socket error %s", self.system_id, exc)

    def datagram_received(self, data: bytes, addr: Address) -> None:
        if not self.enabled:
            return
        for msg in self.decode(data, addr):
            if addr not in self.peers and addr not in self.destinations:
                if len(self.peers) >= MAX_PEERS:
                    self.peers.pop(0)
                self.peers.append(addr)
            try:
                self.on_message(msg, addr)
            except Exception:  # a handler bug must not stop the receive loop
                logger.exception(
                    "sysid %s: handling %s from %s failed", self.system_id, msg.get_type(), addr
                )

    # codec --------------------------------------------------------------------------------
    def decode(self, data: bytes, addr: Address) -> list[Any]:
        """The valid messages in one datagram; everything else is logged and dropped."""
        d = self._decoder
        d.buf = bytearray()
        d.buf_index = 0
        d.expected_length = mavlink.HEADER_LEN_V1 + 2
        d.have_prefix_error = False
        try:
            msgs = d.parse_buffer(data) or []
        except Exception as e:  # pymavlink raises on some malformed input
            self.rx_errors += 1
            self._throttle.warning(
                ("undecodable", addr),
                "sysid %s: dropped %d undecodable bytes from %s: %s",
                self.system_id,
                len(data),
                addr,
                e,
            )
            return []
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.rx_errors += 1
                self._throttle.warning(
                    ("bad data", addr),
                    "sysid %s: dropped bad data from %s: %s",
                    self.system_id,
                    addr,
                    m.reason,
                )
            else:
                good.append(m)
        leftover = len(d.buf) - d.buf_index
        if leftover > 0:
            self.rx_errors += 1
            self._throttle.warning(
                ("truncated", addr),
                "sysid %s: dropped %d bytes of a truncated frame from %s",
                self.system_id,
                leftover,
                addr,
            )
        self.rx_packets += len(good)
        return good

    def send(self, msg: Any, extra: Address | None = None) -> None:
        """Encode and send one message to all destinations and peers (and ``extra``)."""
        if not self.enabled or self.transport is None:
            return
        data = msg.pack(self.encoder)
        self.encoder.seq = (self.encoder.seq + 1) % 256
        for addr in self.destinations:
            self.transport.sendto(data, addr)
        for addr in self.peers:
            self.transport.sendto(data, addr)
        if extra is not None and extra not in self.destinations and extra not in self.peers:
            self.transport.sendto(data, extra)
        self.tx_packets += 1

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
            self.transport = None

    @property
    def local_address(self) -> Address | None:
        """The (host, port) our socket is bound to, once open."""
        if self.transport is None:
            return None
        sockname = self.transport.get_extra_info("sockname")
        return (str(sockname[0]), int(sockname[1]))
