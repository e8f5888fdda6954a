"""`serve` against SITL autopilots (PX4, ArduCopter): the fleet file, the station's log, a stall.

What the PX4 and ArduPilot SITL tests share; each autopilot's own helpers (its processes, its
truth, its ports) stay in px4_sitl.py and ardupilot_sitl.py.
"""

from __future__ import annotations

import asyncio
import calendar
import json
import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np


def fleet_file(
    tmp: Path, vehicles: list[dict[str, Any]], origin: Sequence[float], min_separation: float,
    station: Sequence[str] = (), **top: Any,
) -> Path:
    """tmp/fleet.toml: the SITL fleet's `origin` (lat, lon, AMSL), the station's estimators
    on (plus `station` lines), the test planner settings, one [[vehicles]] table each."""
    lines = [f"origin = [{origin[0]}, {origin[1]}, {origin[2]}]"]
    lines += [f"{k} = {json.dumps(v)}" for k, v in top.items()]
    lines += [
        "[station]",
        "zenoh = false",
        "position_uncertainty = 0.3",
        "estimate_acceleration_bias = true",
        "estimate_hover_thrust = true",
        *station,
        "[planner]",
        f"horizon = 30\ndt = 0.1\nreplan_period = 0.5\nmin_separation = {min_separation}",
        "max_acc = 1.0",
    ]
    for vehicle in vehicles:
        lines.append("[[vehicles]]")
        lines += [f"{k} = {json.dumps(v)}" for k, v in vehicle.items()]
    path = tmp / "fleet.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def log_wall_time(entry_ts: str) -> float:
    """A structured log line's ts ("2026-12-17T21:26:58.872Z") as seconds since the epoch."""
    whole, _, frac = entry_ts.rstrip("Z").partition(".")
    return calendar.timegm(time.strptime(whole, "%Y-%m-%dT%H:%M:%S")) + float("0." + (frac or "0"))


def messages(stderr: str) -> list[str]:
    """The messages of `serve`'s structured (JSON line) log."""
    return [json.loads(line)["msg"] for line in stderr.splitlines() if line.startswith("{")]


def flight_end(stderr: str) -> float:
    """Wall time [s] at which the station ended the flight (its "flying -> finishing")."""
    for line in stderr.splitlines():
        if line.startswith("{") and "flying -> finishing" in line:
            return log_wall_time(json.loads(line)["ts"])
    raise AssertionError("the flight never ended: " + stderr[-3000:])


def steady_state_errors(stderr: str) -> list[float | None]:
    """Each vehicle's steady-state error at its goal [m] in the station's estimate, from
    `serve`'s "done:" line (None: it never arrived)."""
    for message in messages(stderr):
        if message.startswith("done:") and "steady-state error at goal" in message:
            listed = message.rsplit("steady-state error at goal", 1)[1].strip().removesuffix("m")
            return [None if x.strip() == "None" else float(x)
                    for x in listed.strip().strip("[]").split(",")]
    raise AssertionError("no done: line: " + stderr[-3000:])


@dataclass
class Stall:
    """What `stall_in_flight` saw: the station, the horizontal motion [m] during the stall,
    whether `ready` held when it began, and `after()` right after it."""

    station: Any
    moved: float
    ready: bool
    after: Any


async def stall_in_flight(
    config: Any, position: Callable[[], np.ndarray], ready: Callable[[], bool] = lambda: True,
    after: Callable[[], Any] = lambda: None, settle: float = 3.0,
) -> Stall:
    """In-process `serve` of `config` with its loop blocked for 2 s once it has flown 3 s (and
    `ready()`, for at most 90 s); stopped `settle` s after the stall. `position()` is the
    vehicle's true position [m], sampled before and after the stall."""
    from gcs.cli.serve import serve as serve_fleet

    stop = asyncio.Event()
    flying: list[float] = []
    seen: list[Any] = []

    class Flying(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            if "streaming -> flying" in record.getMessage():
                flying.append(time.monotonic())

    async def stall() -> None:
        was_ready = False
        for _ in range(900):  # bounded: until it has flown 3 s (and is ready), at most 90 s
            await asyncio.sleep(0.1)
            was_ready = ready()
            if flying and time.monotonic() > flying[0] + 3.0 and was_ready:
                break
        before = position().copy()
        time.sleep(2.0)  # noqa: ASYNC251 - the stall under test
        seen.extend([float(np.linalg.norm((position() - before)[:2])), was_ready, after()])
        await asyncio.sleep(settle)
        stop.set()

    handler = Flying()
    station_logger = logging.getLogger("gcs.station.ground_station")
    level = station_logger.level
    station_logger.setLevel(logging.INFO)
    station_logger.addHandler(handler)
    try:
        task = asyncio.create_task(stall())
        station = await serve_fleet(config, stop=stop)
        await task
    finally:
        station_logger.removeHandler(handler)
        station_logger.setLevel(level)
    moved, was_ready, then = seen
    return Stall(station, moved, was_ready, then)
