"""Free UDP ports on this machine, for the loopback links of `swarm-gcs sim`."""

from __future__ import annotations

import logging
import random
import socket
from pathlib import Path

from gcs.exceptions import GcsError

logger = logging.getLogger(__name__)

HOST = "127.0.0.1"


EPHEMERAL = Path("/proc/sys/net/ipv4/ip_local_port_range")
LOWEST = 20000


def ephemeral_range(path: Path = EPHEMERAL) -> tuple[int, int]:
    """The kernel's range for the ports it picks itself (Linux's default where unreadable)."""
    try:
        lo, hi = (int(x) for x in path.read_text().split())
    except (OSError, ValueError):
        return 32768, 60999
    return lo, hi


def free_udp_ports(count: int, host: str = HOST, attempts: int = 50,
                   ephemeral: tuple[int, int] | None = None) -> int:
    """A base port such that base .. base + count - 1 are free UDP ports on `host`.

    Ports are drawn at random outside the kernel's ephemeral range where there is room
    (between 20000 and the range, or above it; anywhere in 1024-65535 if neither has room,
    the race then being possible again): a socket that sends without
    binding (each simulated vehicle's) gets a port from that range, and one landed in a
    51-port range between the check and the station's bind (a 50-vehicle `sim` failed to
    start with BIND_ERROR). Drawn at random so that concurrent runs rarely try the same
    range; each candidate range is bound and released at once. GcsError after `attempts`.
    """
    lo, hi = ephemeral if ephemeral is not None else ephemeral_range()
    spans = [(a, b - count + 1) for a, b in ((LOWEST, lo), (hi + 1, 65536)) if b - count >= a]
    if not spans:  # a host whose ephemeral range is (nearly) everything: risk the race
        logger.debug("no %d ports outside the ephemeral range %d-%d", count, lo, hi)
        spans = [(1024, 65536 - count + 1)]
    rng = random.Random()
    for _ in range(attempts):
        a, b = rng.choices(spans, weights=[b - a for a, b in spans])[0]
        base = rng.randrange(a, b)
        sockets = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind((host, port))
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
        return base
    raise GcsError(f"no {count} consecutive free UDP ports on {host} after {attempts} tries")


def free_tcp_port(host: str = HOST) -> int:
    """A TCP port on `host` that was free a moment ago (the kernel's pick), e.g. for a zenoh
    router on loopback."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])
