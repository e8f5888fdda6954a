"""A companion as a process: its zenoh session, signals, logging and its log left behind.

`run_companion` is what `swarm-gcs onboard` runs and what `swarm-gcs sim --execution onboard`
starts once per drone (`companion_process`, in a process of its own: a companion shares nothing
with the station but zenoh). SIGINT or SIGTERM end the flight: the vehicle holds (or lands with
`land_at_end`) and the process exits.
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import os
import pickle
import signal
import sys
from pathlib import Path

from gcs.onboard.companion import Companion, CompanionSpec
from gcs.station.log import StationLog
from planner.protocol.zenoh_transport import open_session

logger = logging.getLogger(__name__)

SWITCH_INTERVAL = 0.0005
"""[s] The interpreter's thread switch interval (as an agent process's: zenoh's threads hand
each message to Python quickly while the agent computes)."""


async def _run(spec: CompanionSpec, cost: Path | None = None) -> StationLog:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, stop.set)
        except (NotImplementedError, RuntimeError):  # not the main thread
            pass
    session = open_session(spec.zenoh_file, dict(spec.zenoh_settings))
    try:
        companion = Companion(spec, session)
        log = await companion.run(stop)
        if cost is not None:
            fields = dataclasses.asdict(companion.planner.cost)
            fields.pop("_start")
            cost.write_text(json.dumps(fields))
        clocks = {j: round(1e3 * d, 1) for j, d in companion.planner.offsets.offsets().items()}
        logger.info("companion %d stopped: %d replans, %d deadline misses, %d rounds, %d "
                    "reports missing, %d rounds isolated, steady-state error %s m, the others' "
                    "reports' least delay %s ms (gcs.onboard.clock_offsets)", spec.drone,
                    log.replans, log.deadline_misses, companion.planner.rounds,
                    companion.planner.reports_missing, companion.planner.isolated_rounds,
                    log.steady_state_errors(), clocks)
        return log
    finally:
        session.close()


def run_companion(spec: CompanionSpec, result: str | Path | None = None) -> StationLog:
    """Fly `spec`'s drone until SIGINT/SIGTERM or the station's hold or land; its station
    log (pickled to `result` when given)."""
    sys.setswitchinterval(SWITCH_INTERVAL)
    log = asyncio.run(_run(spec, None if result is None else Path(result).with_suffix(".json")))
    if result is not None:  # and the rounds' cost beside it (benchmarks/bench_onboard.py)
        Path(result).write_bytes(pickle.dumps(log))
    return log


def companion_process(spec: CompanionSpec, log_file: str, result: str) -> None:
    """A child process's target: `run_companion` logging to `log_file`, in a process group of
    its own (with its MAVSDK server), so that a crash is simulated by killing the group: a
    companion computer that dies takes its MAVLink link with it."""
    os.setpgrp()
    handler = logging.FileHandler(log_file)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    root = logging.getLogger()
    root.addHandler(handler)
    root.setLevel(os.environ.get("SWARM_GCS_COMPANION_LOG", "INFO"))
    logging.getLogger("mavsdk").setLevel(logging.WARNING)
    try:
        run_companion(spec, result)
    except Exception:
        logger.exception("companion %d failed", spec.drone)
        raise
