"""Planner agents as child processes on this machine (`--planners processes`).

`AgentProcesses` runs one `swarm-gcs agent` process per group of drones, each connected to the
station's zenoh endpoint, and stops them all at the end (SIGINT, then SIGKILL after
`STOP_TIMEOUT`). `loopback_fleet` builds the station's side: a zenoh session in router mode on
a free loopback port, so that the agents need nothing but that endpoint.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from gcs.ports import HOST, free_tcp_port

logger = logging.getLogger(__name__)

BLAS_THREADS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
STOP_TIMEOUT = 5.0
"""[s] for an agent process to exit after SIGINT before it is killed."""

NICENESS = 10
"""How much lower than the station's the agent processes' scheduling priority is. On a machine
they share with the station, the vehicles' setpoints come first: a late round has its safe
fallback, a stopped setpoint stream does not (24 agents at the station's priority on 2 cores
starved it, and every vehicle took its failsafe within 6 s)."""


class AgentProcesses:
    """`swarm-gcs agent` processes of fleet `fleet`, one per group of `groups`.

    Args:
        fleet: Fleet name.
        groups: The drones of each process, e.g. [[0], [1], [2]].
        connect: The zenoh endpoint the agents connect to, e.g. "tcp/127.0.0.1:7447".
        zenoh_file: Their zenoh JSON5 config (default: config/zenoh's loopback defaults).
        log_dir: Where each process's stderr goes (agent-<first drone>.log); None: discarded.
    """

    def __init__(self, fleet: str, groups: Sequence[Sequence[int]], connect: str,
                 zenoh_file: str | Path | None = None, log_dir: str | Path | None = None) -> None:
        self.fleet = fleet
        self.groups = [list(g) for g in groups]
        self.connect = connect
        self.zenoh_file = zenoh_file
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.processes: dict[int, subprocess.Popen[bytes]] = {}
        self.verbosity: list[str] = []  # e.g. ["-v", "-v"] for the agents' debug log

    def command(self, group: Sequence[int]) -> list[str]:
        cmd = [sys.executable, "-m", "gcs.cli", *self.verbosity, "agent", "--fleet", self.fleet,
               "--drones", ",".join(str(i) for i in group), "--connect", self.connect]
        if self.zenoh_file is not None:
            cmd += ["--zenoh", str(self.zenoh_file)]
        return cmd

    def start(self) -> None:
        """Start every group's process (not waiting for its agents: see liveliness)."""
        for k in range(len(self.groups)):
            self.start_group(k)

    def start_group(self, k: int) -> None:
        """(Re)start the process of group `k`."""
        old = self.processes.get(k)
        if old is not None and old.poll() is None:
            return
        group = self.groups[k]
        err: Any = subprocess.DEVNULL
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            err = open(self.log_dir / f"agent-{group[0]}.log", "ab")  # noqa: SIM115
        # One thread of BLAS per agent: several agents share the cores, and idle BLAS
        # threads spin.
        env = {**{v: "1" for v in BLAS_THREADS}, **os.environ, "PYTHONUNBUFFERED": "1"}
        self.processes[k] = subprocess.Popen(
            self.command(group), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=err, env=env,
        )
        if err is not subprocess.DEVNULL:
            err.close()
        pid = self.processes[k].pid
        try:
            # Set from here, not in the child before exec: the station has threads.
            os.setpriority(os.PRIO_PROCESS, pid, os.getpriority(os.PRIO_PROCESS, 0) + NICENESS)
        except OSError as e:  # it has already exited (its log says why)
            logger.warning("agent process %d: could not lower its priority (%s)", pid, e)
        logger.info("agent process for drones %s started (pid %d)", group, pid)

    def kill_group(self, k: int) -> None:
        """Kill the process of group `k` at once (SIGKILL: as a crash would)."""
        proc = self.processes.get(k)
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(STOP_TIMEOUT)

    def stop(self) -> None:
        """Stop every process: SIGINT, then SIGKILL after `STOP_TIMEOUT` (idempotent)."""
        for proc in self.processes.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in self.processes.values():
            try:
                proc.wait(STOP_TIMEOUT)
            except subprocess.TimeoutExpired:
                logger.warning("agent process %d did not stop: killing it", proc.pid)
                proc.kill()
                proc.wait(STOP_TIMEOUT)
        self.processes = {}


def loopback_fleet(config: Any, fleet: str, size: int, budget: float,
                   log_dir: str | Path | None = None) -> tuple[Any, AgentProcesses]:
    """A `ZenohFleet` in router mode on a free loopback port and one agent process per drone
    connected to it (not yet started)."""
    from gcs.planning.zenoh_planner import ZenohFleet

    endpoint = f"tcp/{HOST}:{free_tcp_port()}"
    zfleet = ZenohFleet(config, fleet, budget, size, zenoh_settings={
        "mode": "router", "listen/endpoints": [endpoint],
    })
    return zfleet, AgentProcesses(fleet, [[i] for i in range(size)], endpoint, log_dir=log_dir)
