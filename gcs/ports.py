"""Free UDP ports on this machine, for the loopback links of `swarm-gcs sim`."""

from __future__ import annotations

import random
import socket

from gcs.exceptions import GcsError

HOST = "127.0.0.1"


def free_udp_ports(count: int, host: str = HOST, attempts: int = 50) -> int:
    """A base port such that base .. base + count - 1 are free UDP ports on `host`.

    Ports are drawn at random in 20000..60000 so that concurrent runs rarely try the same
    range; each candidate range is bound and released at once. GcsError after `attempts`.
    """
    rng = random.Random()
    for _ in range(attempts):
        base = rng.randrange(20000, 60000 - count)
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
