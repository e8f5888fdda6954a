"""The one published picture of the station: what the operator console, the terminal live view
and the tests read.

`SnapshotPublisher.run` (`publisher`) builds a `StationSnapshot` every `SNAPSHOT_PERIOD` from
the station's public state (its own task, never the 50 Hz setpoint path) while a reader
`watch`es, and keeps the latest; readers take `latest` and never make the station do work (the
JSON of a snapshot is encoded once, on first request, and cached). Building one costs about 1.4
ms of the loop for 24 vehicles, its JSON (20 kB) 0.9 ms more (`benchmarks/bench_console.py`
reports it from a flight).

A snapshot holds, per vehicle, its state, position and velocity in the fleet frame (x north,
y east, z up) [m], [m/s], its goal and the targets before it, the rest of the plan it flies,
that plan's candidate and certificate, its tracking error and link health; for the fleet, the
figures of `FleetFigures`; and the latest `StationEvent`s (warnings from the station's loggers,
state changes seen between two snapshots). The publisher also keeps a trail of the flown path
(`trail`), sampled every `TRAIL_PERIOD`.

Numbers are rounded for the page ([m] to 1 mm); anything unknown is None (null in JSON).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    pass

Rows = list[list[float] | None]
"""Points [m] (or vectors) as JSON-ready rows, None for one that is not known."""


@dataclass(frozen=True)
class StationEvent:
    """A line of the event log: `seq` increasing, station time `t` [s] (None before the
    flight), `level` ("info", "warning", "error"), `text`."""

    seq: int
    t: float | None
    level: str
    text: str

    def as_dict(self) -> dict[str, Any]:
        return {"seq": self.seq, "t": self.t, "level": self.level, "text": self.text}


@dataclass(frozen=True)
class VehicleSnapshot:
    """One vehicle, fleet frame. `plan` is the rest of the plan it flies, from now, (k, 3) [m]
    (None: it flies none); `route` its targets ahead, the goal last; `telemetry_age` [s] since
    its last telemetry and `telemetry_rate` [Hz] of its position samples; `tracking_error` [m]
    at its last setpoint (None when not flown)."""

    id: int
    state: str
    mode: str
    autopilot: str
    active: bool
    position: list[float] | None
    velocity: list[float] | None
    goal: list[float] | None
    route: Rows
    plan: Rows | None
    candidate: str | None
    certified: bool | None
    tracking_error: float | None
    telemetry_age: float | None
    telemetry_rate: float | None

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class FleetFigures:
    """The fleet's figures: the smallest distance between two vehicles seen at a snapshot so
    far [m] against the `required` min_separation; the closest pair now and its distance [m];
    replan time p50 and last [s]; then the station log's counts, and the longest pause [s] of
    the station's loop or the setpoint streamer's."""

    min_separation: float | None
    required: float
    closest_pair: list[int] | None
    closest_distance: float | None
    replans: int
    replan_p50: float | None
    last_replan: float | None
    deadline_misses: int
    fallbacks: int
    uncertified: int
    messages_lost: int
    estimation_margin: float | None
    min_planned_separation: float | None
    lost: int
    failsafes: int
    resumed: int
    longest_stall: float
    stalls: int
    beyond_tracking_margin: int

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class StationSnapshot:
    """The station at one moment: `seq` increasing, `wall_time` (Unix) [s], station time `t`
    [s] (None before the flight starts), its `state`, the scenario's `name` and `duration` [s];
    `build_time` [s] is what building it cost the station's loop."""

    seq: int
    wall_time: float
    t: float | None
    state: str
    fleet: str
    scenario: str
    duration: float
    vehicles: tuple[VehicleSnapshot, ...]
    figures: FleetFigures
    events: tuple[StationEvent, ...]
    build_time: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {
            "seq": self.seq,
            "wall_time": self.wall_time,
            "t": self.t,
            "state": self.state,
            "fleet": self.fleet,
            "scenario": self.scenario,
            "duration": self.duration,
            "vehicles": [v.as_dict() for v in self.vehicles],
            "figures": self.figures.as_dict(),
            "events": [e.as_dict() for e in self.events],
            "build_time": self.build_time,
        }

    @cached_property
    def json(self) -> bytes:
        """The snapshot as JSON (encoded once, by its first reader)."""
        return json.dumps(self.as_dict(), separators=(",", ":"), allow_nan=False).encode()

    @cached_property
    def text(self) -> str:
        """`json` as text (a WebSocket's text frame), decoded once."""
        return self.json.decode()
