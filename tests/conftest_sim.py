"""Helpers shared by the sim tests (imported by them; not a pytest conftest).

Importing this module also puts the repository root on ``sys.path`` when the project is not
installed (``make`` installs it editable; a bare ``.venv/bin/pytest`` does not).
"""

from __future__ import annotations

import asyncio
import os
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

os.environ["MAVLINK20"] = "1"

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
