"""MAVSDK connection URLs, checked before any vehicle is touched.

MAVSDK 4 (MAVSDK C++ v3) opens `udpin://HOST:PORT` (listen), `udpout://HOST:PORT` (send),
`tcpin://HOST:PORT`, `tcpout://HOST:PORT` and `serial://DEVICE[:BAUD]`. The older `udp://` and
`tcp://` forms are refused by it at run time (`MavsdkConnectionError`, a traceback that names no
vehicle), so they are refused here, with the replacement.
"""

from __future__ import annotations

import socket
from dataclasses import dataclass

SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "serial")
"""URL schemes MAVSDK 4 opens."""
_RENAMED = {"udp": "udpin:// (listen) or udpout:// (send to)", "tcp": "tcpout:// or tcpin://"}
URL_EXAMPLE = 'a MAVSDK connection URL such as "udpin://0.0.0.0:14540" (schemes: ' + (
    ", ".join(s + "://" for s in SCHEMES) + ")"
)
"""What a vehicle's or a network's URL should be, in words."""


@dataclass(frozen=True)
class UrlProblem:
    """Why a URL cannot be opened: `expected` says what would work."""

    expected: str


def check_url(url: object) -> UrlProblem | None:
    """None when MAVSDK can open `url`, else what is wrong with it (and the fix).

    Host names are resolved here (`socket.getaddrinfo`), so a typo fails before any vehicle is
    touched rather than in MAVSDK's I/O thread.
    """
    if not isinstance(url, str) or "://" not in url:
        return UrlProblem(URL_EXAMPLE)
    scheme, rest = url.split("://", 1)
    if scheme in _RENAMED:
        return UrlProblem(f"{_RENAMED[scheme]}: MAVSDK 4 no longer opens {scheme}://")
    if scheme not in SCHEMES:
        return UrlProblem(URL_EXAMPLE)
    if scheme == "serial":
        device, _, baud = rest.partition(":")
        if not device or (baud and not baud.isdigit()):
            return UrlProblem('a serial URL such as "serial:///dev/ttyUSB0:57600"')
        return None
    host, sep, port_text = rest.rpartition(":")
    if not sep or not host or not port_text.isdigit():
        return UrlProblem(f'"{scheme}://HOST:PORT", e.g. "{scheme}://127.0.0.1:14540"')
    port = int(port_text)
    if not 1 <= port <= 65535:
        return UrlProblem(f"a port in 1..65535 in {scheme}://HOST:PORT")
    try:
        socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
    except (OSError, UnicodeError):
        return UrlProblem(f"a host that resolves (could not resolve {host!r}; check the name)")
    return None
