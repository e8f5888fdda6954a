"""What the multi-host tests share: veth links between network namespaces and `swarm-gcs`
processes started in one (tests/test_netns_flight.py, tests/test_onboard_netns.py)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Protocol, TypeVar

import pytest

ROOT = Path(__file__).resolve().parent.parent


def sh(*cmd: str) -> None:
    subprocess.run(cmd, check=True, capture_output=True, timeout=10)


def in_ns(ns: str, *cmd: str) -> None:
    sh("ip", "netns", "exec", ns, *cmd)


def veth(prefix: str, ns_x: str, ip_x: str, ns_y: str, ip_y: str, tag: str) -> str:
    """A veth pair <prefix><tag>x (in ns_x, "" = the root namespace) -- <prefix><tag>y, each
    end with its /24 address and up; the x end's name (deleting it deletes the pair)."""
    x, y = f"{prefix}{tag}x", f"{prefix}{tag}y"
    subprocess.run(["ip", "link", "del", x], capture_output=True)
    sh("ip", "link", "add", x, "type", "veth", "peer", "name", y)
    for dev, ns, ip in ((x, ns_x, ip_x), (y, ns_y, ip_y)):
        if ns:
            sh("ip", "link", "set", dev, "netns", ns)
            in_ns(ns, "ip", "addr", "add", f"{ip}/24", "dev", dev)
            in_ns(ns, "ip", "link", "set", dev, "up")
        else:
            sh("ip", "addr", "add", f"{ip}/24", "dev", dev)
            sh("ip", "link", "set", dev, "up")
    return x


def spawn(ns: str, *args: str, log: Path, module: bool = True) -> subprocess.Popen[bytes]:
    """`swarm-gcs ARGS` (or `python ARGS`, module False) in namespace `ns`."""
    python = [sys.executable, "-m", "gcs.cli"] if module else [sys.executable]
    with open(log, "wb") as err:
        return subprocess.Popen(
            ["ip", "netns", "exec", ns, *python, *args], cwd=ROOT,
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )


def why_not() -> str | None:
    """Why this machine cannot run the test (None when it can)."""
    if sys.platform != "linux":
        return "network namespaces are Linux only"
    if os.geteuid() != 0:
        return "needs root for ip netns and veth links"
    for tool, package in (("ip", "iproute2"), ("nft", "nftables")):
        if shutil.which(tool) is None:
            return f"needs `{tool}` (apt-get install {package})"
    probe = "sgprobe"
    made = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if made.returncode != 0:
        return f"ip netns add fails here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


class Built(Protocol):
    def build(self) -> None: ...
    def remove(self) -> None: ...


N = TypeVar("N", bound=Built)


def built(network: N) -> Iterator[N]:
    """A test's namespaces and links, built, then removed whatever the test did (skipped
    with the reason where this machine cannot have them)."""
    reason = why_not()
    if reason is not None:
        pytest.skip(reason)
    try:
        network.build()
        yield network
    finally:
        network.remove()


def wait_port(ns: str | None, host: str, port: int, timeout: float = 60.0) -> None:
    """Until a TCP connection to host:port from namespace `ns` (None: this one) succeeds."""
    probe = (f"import socket; socket.create_connection(({host!r}, {port}), timeout=1).close()")
    cmd = [sys.executable, "-c", probe]
    if ns is not None:
        cmd = ["ip", "netns", "exec", ns, *cmd]
    end = time.monotonic() + timeout
    while subprocess.run(cmd, capture_output=True, timeout=10).returncode != 0:
        if time.monotonic() > end:
            raise AssertionError(f"nothing listens on {host}:{port} after {timeout:g} s")
        time.sleep(0.2)
