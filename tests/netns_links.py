"""What the multi-host tests share: veth links between network namespaces and `swarm-gcs`
processes started in one (tests/test_netns_flight.py, tests/test_onboard_netns.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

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
