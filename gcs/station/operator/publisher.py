"""Builds the station's snapshot (gcs/station/operator/snapshot.py) every `SNAPSHOT_PERIOD`
while a reader watches, keeps the trail of the flown path, and feeds it the station's warnings
(`EventFeed`)."""

from __future__ import annotations

import asyncio
import collections
import logging
import math
import threading
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from flightmath.log_throttle import Throttle
from flightmath.separation import closest_pairs
from gcs.vehicles.session import LinkState
from planner.protocol.plan import Plan

if TYPE_CHECKING:
    from gcs.station.ground_station import GroundStation

from gcs.station.operator.snapshot import (
    FleetFigures,
    Rows,
    StationEvent,
    StationSnapshot,
    VehicleSnapshot,
)

logger = logging.getLogger(__name__)

SNAPSHOT_PERIOD = 0.2
"""[s] Between two snapshots (the page redraws at this rate). Half the cost of 0.1 s, at which
sphere24 with a page open on this 2-core machine, loaded by other jobs, lost separation in two
of four flights (loads 9-10; none of three without the console, none at load 4)."""
TRAIL_PERIOD = 0.5
"""[s] Between two samples of the flown path."""
TRAIL_SAMPLES = 600
"""Samples of the flown path kept (5 min at `TRAIL_PERIOD`)."""
EVENTS_KEPT = 200
"""Events kept by the feed; the latest `EVENTS_SHOWN` are in each snapshot."""
EVENTS_SHOWN = 50
PLAN_STRIDE = 2
"""Every this many of a plan's points are in a snapshot (0.2 s apart at the seed's dt; the
plan's end always): half the JSON, the same line on the page."""
LOG_PERIOD = 5.0
"""[s] A snapshot that fails to build is logged at most once per this."""
RATE_WINDOW = 1.0
"""[s] Telemetry rates are counted over at least this long."""
WATCHED_LOGGERS = ("gcs", "planner")
"""The feed keeps the warnings (and worse) of these loggers and their children."""
NOT_SHOWN = (LinkState.LOST, LinkState.STOPPED, LinkState.IDLE, LinkState.CONNECTING)
"""Vehicles in these states have no position worth measuring separation on."""


def _num(x: float, digits: int = 3) -> float | None:
    return round(float(x), digits) if math.isfinite(x) else None




def _rows(a: Any, digits: int = 3) -> Rows:
    """The rows of array `a`, rounded; None for a row with a NaN or inf (one numpy pass: a
    snapshot of 24 vehicles' plans is some 2,000 numbers)."""
    rounded = np.round(np.asarray(a, dtype=float), digits)
    rows: Rows = rounded.tolist()
    finite = np.isfinite(rounded).all(axis=1)
    if not finite.all():
        rows = [r if ok else None for r, ok in zip(rows, finite)]
    return rows


class EventFeed(logging.Handler):
    """Keeps the latest `EVENTS_KEPT` events: warnings of the watched loggers (from any
    thread) and the lines the publisher adds."""

    def __init__(self, time: Any) -> None:
        super().__init__(logging.WARNING)
        self._lock = threading.RLock()  # `add` comes from the loop and from logging threads
        self.time = time
        self.events: collections.deque[StationEvent] = collections.deque(maxlen=EVENTS_KEPT)
        self._seq = 0

    def add(self, level: str, text: str) -> None:
        with self._lock:
            self._seq += 1
            t = self.time()
            self.events.append(StationEvent(self._seq, _num(t, 2) if t >= 0 else None, level, text))

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self.add(record.levelname.lower(), record.getMessage())
        except Exception:  # a log line the feed cannot take is not the station's problem
            self.handleError(record)

    def attach(self) -> None:
        for name in WATCHED_LOGGERS:
            logging.getLogger(name).addHandler(self)

    def detach(self) -> None:
        for name in WATCHED_LOGGERS:
            logging.getLogger(name).removeHandler(self)

    def latest(self, count: int = EVENTS_SHOWN) -> tuple[StationEvent, ...]:
        events = list(self.events)
        return tuple(events[-count:])


class SnapshotPublisher:
    """Builds the station's snapshot every `period` [s] (`run`, a task of the station)."""

    def __init__(self, station: GroundStation, fleet: str, period: float = SNAPSHOT_PERIOD) -> None:
        self.station = station
        self.fleet = fleet
        self.period = period
        self.latest: StationSnapshot | None = None
        self.watchers = 0
        self.feed = EventFeed(station.time)
        self._seq = 0
        self._min_separation = math.inf
        self._states: list[str] | None = None
        self._station_state = ""
        self._samples: list[collections.deque[tuple[float, int]]] = [
            collections.deque() for _ in station.links
        ]
        self._trail: collections.deque[tuple[float, list[list[float] | None]]] = (
            collections.deque(maxlen=TRAIL_SAMPLES)
        )
        self._next_trail = -math.inf
        self._published = asyncio.Event()

    def watch(self) -> None:
        """A reader (the console, the live view) starts reading: snapshots are built from
        now on, while any reader watches (none: the station does no work for them)."""
        self.watchers += 1

    def unwatch(self) -> None:
        self.watchers = max(self.watchers - 1, 0)

    async def run(self) -> None:
        """Publish while watched until cancelled (the feed listens meanwhile); a snapshot
        that cannot be built is logged (at most every `LOG_PERIOD`), the last one stays."""
        throttle = Throttle(logger, LOG_PERIOD, self.station.clock)
        self.feed.attach()
        try:
            while True:
                if self.watchers:
                    try:
                        self.publish()
                    except Exception as e:  # the picture of a flight must never stop it
                        throttle.error("build", "station snapshot not built: %r", e)
                await asyncio.sleep(self.period)
        finally:
            self.feed.detach()

    def trail(self) -> dict[str, Any]:
        """The flown path so far: station times `t` [s] and per sample every vehicle's
        position (fleet frame [m], None without one)."""
        samples = list(self._trail)
        return {"t": [t for t, _ in samples], "positions": [p for _, p in samples]}

    def publish(self) -> StationSnapshot:
        """Build a snapshot now and make it the latest (waking who waits in `newer`)."""
        self.latest = snapshot = self.build()
        published, self._published = self._published, asyncio.Event()
        published.set()
        return snapshot

    async def newer(self, seq: int) -> StationSnapshot:
        """The latest snapshot once it is newer than `seq` (at once if it is already)."""
        while self.latest is None or self.latest.seq <= seq:
            await self._published.wait()
        return self.latest

    def build(self) -> StationSnapshot:
        started = time.perf_counter()
        station = self.station
        now = station.clock()
        t = station.time()
        positions, velocities = station.fleet.states()
        shown = np.array([link.state not in NOT_SHOWN for link in station.links])
        measured = np.where(shown[:, None], positions, np.nan)
        pairs, distances = closest_pairs(measured[None])
        pair = [int(pairs[0, 0]), int(pairs[0, 1])] if pairs[0, 0] >= 0 else None
        closest = float(distances[0])
        if pair is not None:
            self._min_separation = min(self._min_separation, closest)
        self._note_changes()
        active, fleet = station.fleet.active(), station.fleet
        # the plan each flies now (a staged one once its t0 has come), as `plan_at` says
        flown = [q if q is not None and t >= q.t0 else p
                 for p, q in zip(fleet.plans, fleet.pending)]  # fmt: skip
        paths, routes = self._paths(t, flown)
        state_rows = zip(_rows(positions), _rows(velocities))
        vehicles = tuple(
            self._vehicle(i, now, p, v, bool(active[i]), flown[i], paths[i], routes[i])
            for i, (p, v) in enumerate(state_rows)
        )
        if t >= 0 and t >= self._next_trail - self.period / 2:  # the flight's path
            self._next_trail = t + TRAIL_PERIOD
            self._trail.append((round(t, 2), [v.position for v in vehicles]))
        self._seq += 1
        return StationSnapshot(
            seq=self._seq,
            wall_time=round(time.time(), 3),
            t=_num(t, 3) if t >= 0 else None,
            state=station.state,
            fleet=self.fleet,
            scenario=station.scenario.name,
            duration=station.scenario.duration,
            vehicles=vehicles,
            figures=self._figures(pair, closest),
            events=self.feed.latest(),
            build_time=round(time.perf_counter() - started, 6),
        )

    def _note_changes(self) -> None:
        """Station and vehicle state changes since the last snapshot, as events."""
        station = self.station
        if station.state != self._station_state:
            self.feed.add("info", f"station: {station.state}")
            self._station_state = station.state
        states = [link.state.value for link in station.links]
        if self._states is not None:
            for i, (was, now) in enumerate(zip(self._states, states)):
                if was != now:
                    level = "warning" if now in ("lost", "failsafe") else "info"
                    self.feed.add(level, f"vehicle {i}: {was} -> {now}")
        self._states = states

    def _rate(self, i: int, now: float, samples: int) -> float | None:
        window = self._samples[i]
        window.append((now, samples))
        while len(window) > 2 and now - window[1][0] >= RATE_WINDOW:
            window.popleft()
        then, before = window[0]
        return round((samples - before) / (now - then), 1) if now - then > 0 else None

    def _paths(
        self, t: float, flown: Sequence[Plan | None]
    ) -> tuple[list[Rows | None], list[Rows]]:
        """Each vehicle's plan from now on (None without one) and its route, as rows [m],
        rounded in one numpy pass for the whole fleet (per-vehicle passes cost 10 times more)."""
        parts: list[Any] = []
        for i, plan in enumerate(flown):
            parts.append(np.asarray(self.station.mission.route(i)))
            if plan is not None and t >= 0:
                k = min(max(int((t - plan.t0) / plan.dt) + 1, 0), plan.horizon)
                ahead = plan.positions[k:]
                ahead = ahead[::-1][::PLAN_STRIDE][::-1]  # every PLAN_STRIDE-th, its end kept
                parts.append(np.vstack([plan.sample(t)[0], ahead]))
            else:
                parts.append(np.empty((0, 3)))
        rows = _rows(np.vstack(parts))
        out: list[Rows] = []
        start = 0
        for part in parts:
            out.append(rows[start : start + len(part)])
            start += len(part)
        routes, paths = out[0::2], out[1::2]
        return [p if q is not None and p else None for p, q in zip(paths, flown)], routes

    def _vehicle(
        self, i: int, now: float, p: list[float] | None, v: list[float] | None, active: bool,
        plan: Plan | None, path: Rows | None, route: Rows,
    ) -> VehicleSnapshot:
        link = self.station.links[i]
        tel = link.telemetry
        flown = link.state in (LinkState.STREAMING, LinkState.OFFBOARD)
        errors = self.station.log.tracking_errors[i]
        autopilot = getattr(link, "autopilot", None)
        return VehicleSnapshot(
            id=i,
            state=link.state.value,
            mode=tel.flight_mode,
            autopilot=str(getattr(autopilot, "name", "-")),
            active=active,
            position=p,
            velocity=v,
            goal=route[-1],
            route=route,
            plan=path,
            candidate=None if plan is None else plan.candidate,
            certified=None if plan is None else bool(plan.certified),
            tracking_error=_num(errors[-1]) if errors and flown else None,
            telemetry_age=_num(now - tel.last_update, 3),
            telemetry_rate=self._rate(i, now, tel.samples),
        )  # fmt: skip

    def _figures(self, pair: list[int] | None, closest: float) -> FleetFigures:
        station = self.station
        log = station.log
        times: Sequence[float] = log.plan_times
        return FleetFigures(
            min_separation=_num(self._min_separation),
            required=station.scenario.planner.min_separation,
            closest_pair=pair,
            closest_distance=_num(closest) if pair is not None else None,
            replans=log.replans,
            replan_p50=_num(float(np.median(times)), 4) if len(times) else None,
            last_replan=_num(station.last_plan_time, 4),
            deadline_misses=log.deadline_misses,
            fallbacks=log.fallbacks,
            uncertified=log.uncertified,
            messages_lost=log.messages_lost,
            estimation_margin=_num(log.estimation_margin),
            min_planned_separation=_num(log.min_planned_separation),
            lost=len(log.lost),
            failsafes=len(log.failsafes),
            resumed=len(log.resumed),
            longest_stall=round(max(station.longest_stall().values()), 3),
            stalls=log.stalls,
            beyond_tracking_margin=log.beyond_tracking_margin,
        )
