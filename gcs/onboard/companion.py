"""One drone on its companion computer (`swarm-gcs onboard`): it flies itself, in step with the
others, under the supervising station's orders.

`Companion` holds a one-vehicle `GroundStation` over the drone's own autopilot link (connect,
take-off, offboard, the setpoint stream, its failsafe and recovery, hold and land: the same
code as `serve`'s), whose planner is an `OnboardPlanner` (the drone's agent, planning with the
other companions over zenoh). It

- waits for the station's mission order (`messages.MissionOrder`) and starts the flight at its
  epoch, as every other companion does: their replan rounds then fall due together;
- takes goal changes on ``goal/<drone>`` (JSON [x, y, z], as `serve` does) and the mode: on
  "hold" or "land" it stops flying its vehicle and holds (or lands) it;
- when the station's liveliness token goes (the station or its link is gone) keeps flying
  its mission (`on_station_loss = "continue"`, the default) or holds (`"hold"`); the order
  of a station that comes back is taken as it comes;
- puts its drone's report on ``onboard/state/<drone>`` each round, and every `REPORT_PERIOD`
  while it does not plan (before the start, once holding), so that the station sees it.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from flightmath.log_throttle import Throttle
from gcs.config.station import StationConfig
from gcs.config.vehicles import VehicleConfig
from gcs.onboard.messages import DroneReport, MissionOrder, decode_order
from gcs.onboard.onboard_planner import WARMUP_LEAD, WARMUP_ROUNDS, OnboardPlanner
from gcs.planning.backends import planned_config
from gcs.station.ground_station import GroundStation
from gcs.station.log import StationLog
from gcs.station.operator.goals import check_goal, goal_key
from gcs.station.replan import planner_envelopes
from planner.config import GraphConfig, GraphKind
from planner.exceptions import WireError
from planner.protocol.zenoh_transport import DropLog, mission_key, station_alive_key
from planner.scenarios.scenario import Scenario

logger = logging.getLogger(__name__)

REPORT_PERIOD = 0.5
"""[s] Between two reports while the companion does not plan."""


@dataclass(frozen=True)
class CompanionSpec:
    """Everything one companion needs (picklable: `swarm-gcs sim --execution onboard` starts
    each in a process of its own).

    Attributes:
        scenario: The whole fleet's scenario.
        drone: This companion's drone.
        vehicle: Its vehicle's link.
        station: Its station settings (rates, gains, timeouts, on_station_loss).
        fleet: Fleet name.
        zenoh_file: Its zenoh JSON5 config (None: defaults, multicast scouting off).
        zenoh_settings: Settings on top (e.g. {"connect/endpoints": [...]}).
    """

    scenario: Scenario
    drone: int
    vehicle: VehicleConfig
    station: StationConfig
    fleet: str
    zenoh_file: str | None = None
    zenoh_settings: tuple[tuple[str, Any], ...] = ()


def single_scenario(scenario: Scenario, drone: int) -> Scenario:
    """`scenario` for its drone `drone` alone: its companion's station flies that one vehicle
    (the graph among the drones is the fleet request's, built by `OnboardPlanner`)."""
    kind: GraphKind = "none" if scenario.graph.kind == "none" else "complete"
    return replace(scenario, name=f"{scenario.name}-{drone}", drones=(scenario.drones[drone],),
                   graph=GraphConfig(kind=kind))


class Companion:
    """Drone `spec.drone`'s companion over the open zenoh `session` (the caller's)."""

    def __init__(self, spec: CompanionSpec, session: Any) -> None:
        self.spec = spec
        self.session = session
        self.drone = spec.drone
        self.fleet = spec.fleet
        cfg = spec.station
        self.planner = OnboardPlanner(
            session, spec.fleet, spec.drone, spec.scenario, planned_config(spec.scenario, cfg),
            cfg.deadline_fraction * spec.scenario.planner.replan_period, cfg.lost_timeout,
            cfg.lost_coast,
        )  # fmt: skip
        # (its rounds' requests are the companions', built from their reports: no station
        # widens a vehicle's margin there, gcs.tracking.margins)
        self.station = GroundStation(
            single_scenario(spec.scenario, spec.drone), [spec.vehicle],
            replace(cfg, zenoh=False, widen_tracking_margin=False),
            planner=self.planner, fleet=spec.fleet, start_gate=self._start_gate,
            warmup_rounds=WARMUP_ROUNDS,
        )  # fmt: skip
        self.order: MissionOrder | None = None
        self.station_alive = False
        self.station_lost = 0
        """Times the station's liveliness token went."""
        self.drops = DropLog(f"orders to companion {spec.drone}")
        self._throttle = Throttle(logger, 5.0)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._changed = asyncio.Event()
        self._subscribers: list[Any] = []

    # ------------------------------------------------------------------ zenoh's thread
    def _on_order(self, sample: Any) -> None:
        try:
            order = decode_order(sample.payload.to_bytes(), self.fleet)
        except WireError as e:
            self.drops.drop(e.reason, str(e))
            return
        except Exception as e:  # never into zenoh's thread
            self.drops.drop("malformed", f"{type(e).__name__}: {e}")
            return
        self._call(self._take_order, order)

    def _on_goal(self, sample: Any) -> None:
        try:
            goal = check_goal(json.loads(sample.payload.to_bytes().decode("utf-8")))
        except (ValueError, UnicodeDecodeError) as e:
            self.drops.drop("malformed", f"goal of drone {self.drone}: {e}")
            return
        self._call(self._take_goal, goal)

    def _on_station(self, sample: Any) -> None:
        import zenoh

        self._call(self._take_station, sample.kind == zenoh.SampleKind.PUT)

    def _call(self, fn: Any, *args: Any) -> None:
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(fn, *args)

    # ------------------------------------------------------------------ the loop's side
    def _take_order(self, order: MissionOrder) -> None:
        old = self.order
        if old is not None and order.seq < old.seq and order.epoch == old.epoch:
            return
        if old is not None and order.epoch != old.epoch and old.mode == "fly":
            logger.warning("companion %d: a new station epoch %.3f (was %.3f): kept the old",
                           self.drone, order.epoch, old.epoch)
            order = replace(order, epoch=old.epoch)
        if old is None or order != old:
            logger.info("companion %d: order %s", self.drone, order)
        self.order = self.planner.order = order
        self._changed.set()

    def _take_goal(self, goal: tuple[float, float, float]) -> None:
        logger.info("companion %d: new goal %s", self.drone, goal)
        self.station.set_goal(0, np.array(goal))

    def _take_station(self, alive: bool) -> None:
        if alive != self.station_alive:
            logger.warning("companion %d: the station is %s", self.drone,
                           "here" if alive else "gone")
        if self.station_alive and not alive:
            self.station_lost += 1
        self.station_alive = alive
        self._changed.set()

    async def _start_gate(self) -> float:
        """The clock's time at the order's epoch, returned WARMUP_LEAD before it (when the
        warm-up rounds start, at every companion)."""
        while self.order is None or self.order.mode != "fly":
            self._changed.clear()
            await self._changed.wait()
        epoch_mono = self.station.clock() + (self.order.epoch - time.time())
        self.planner.warmup_start = epoch_mono - WARMUP_LEAD
        delay = epoch_mono - WARMUP_LEAD - self.station.clock()
        if delay > 0:
            await asyncio.sleep(delay)
        logger.info("companion %d: flight starts at epoch %.3f (in %.2f s)", self.drone,
                    self.order.epoch, epoch_mono - self.station.clock())
        return epoch_mono

    def _ending(self) -> str | None:
        """Why the flight should end now ("hold", "land"), or None."""
        if self.order is not None and self.order.mode in ("hold", "land"):
            return self.order.mode
        if (not self.station_alive and self.station_lost
                and self.spec.station.on_station_loss == "hold"):
            return "hold"
        return None

    def report(self) -> DroneReport:
        """Its drone now, outside the rounds (round -1)."""
        p, v = self.station.state_of(0)
        targets = self.station.mission.targets()
        return DroneReport(
            drone=self.drone, round_id=-1, t=_finite_or(self.station.time(), -1.0),
            position=np.nan_to_num(p), velocity=np.nan_to_num(v), reference=targets[0],
            active=False, link=self.station.links[0].state.value, phase=self.station.state,
            replans=self.station.log.replans,
            deadline_misses=self.station.log.deadline_misses, order=self.order,
        )

    def _report_staged(self) -> None:
        """Its last round's report again, once, with the plan that round gave it once its
        station staged it: a report carries the plan flown before its round, and a
        neighbour that misses the next one plans with the plan it flies (the one before
        would be a round old, and the certificate's committed motion with it)."""
        own, staged = self.planner.last_own, self.station.fleet.flown()[0]
        if own is None or staged is None or own.flown is not None and (
                own.flown.round_id, own.flown.t0) == (staged.round_id, staged.t0):
            return
        update = replace(own, flown=replace(staged, drone=self.drone))
        self.planner.last_own = update
        self.planner.publish(update)

    async def _report(self) -> None:
        """Its state into the planner's reports, and a report of its own while not planning."""
        last_rounds, last_round = -1, self.station.clock()
        stalled = 2.0 * self.spec.scenario.planner.replan_period
        while True:
            link = self.station.links[0].state.value
            self.planner.link, self.planner.phase = link, self.station.state
            self.planner.counters = (self.station.log.replans, self.station.log.deadline_misses)
            self.planner.braking = planner_envelopes(self.station.links)[0]
            now = self.station.clock()
            # a stall: no round for that long from the flight's start (station time 0) on;
            # the warm-up's round, up to 3.4 s before, is not the last (reports made then
            # replaced the first round's at the others: not planned, not expected)
            if (self.planner.rounds != last_rounds or self.station.state != "flying"
                    or self.station.time() < 0):
                last_rounds, last_round = self.planner.rounds, now
            # in flight the rounds' reports say it all (one of these, "not planned", between
            # two rounds made the others plan round it as an obstacle, and one left as its
            # last hid the plan it flew when its companion died); only rounds that stopped
            # coming call for one
            if self.station.state != "flying" or now - last_round > stalled:
                if not math.isnan(self.station.state_of(0)[0][0]):
                    self.planner.publish(self.report())
            else:
                self._report_staged()
            await asyncio.sleep(REPORT_PERIOD)

    async def run(self, stop: asyncio.Event) -> StationLog:
        """Fly until `stop` is set or the station orders hold or land; the vehicle holds (or
        lands) then. Returns the station's log."""
        self._loop = asyncio.get_running_loop()
        fleet = self.fleet
        self._subscribers = [
            self.session.declare_subscriber(mission_key(fleet), self._on_order),
            self.session.declare_subscriber(goal_key(fleet, self.drone), self._on_goal),
            self.session.liveliness().declare_subscriber(
                station_alive_key(fleet), self._on_station, history=True),
        ]
        station = self.station
        reporter = asyncio.create_task(self._report(), name="reports")
        try:
            starting = asyncio.create_task(station.start())
            if await self._until(starting, stop):
                await station.finish(land=self._ending() == "land")
                return station.log
            starting.result()
            flying = asyncio.create_task(station.fly(None))
            await self._until(flying, stop)
            if flying.done() and not flying.cancelled() and flying.exception() is not None:
                logger.error("companion %d: %s", self.drone, flying.exception())
            await station.finish(land=self._ending() == "land")
            # the vehicle holds: its reports go on until stopped, for the station's view
            await stop.wait()
            return station.log
        finally:
            if station.state not in ("finishing", "done"):
                try:
                    await station.finish()
                except Exception:
                    logger.exception("companion %d: holding the vehicle failed", self.drone)
            reporter.cancel()
            await asyncio.gather(reporter, return_exceptions=True)
            for sub in self._subscribers:
                try:
                    sub.undeclare()
                except Exception as e:  # the session may be closed
                    logger.debug("undeclare: %s", e)
            await station.stop()

    async def _until(self, task: asyncio.Task[Any], stop: asyncio.Event) -> bool:
        """Wait for `task`, `stop` or an ending order; True (task cancelled) unless the task
        ended by itself."""
        while not task.done():
            if stop.is_set() or self._ending() is not None:
                task.cancel()
                await asyncio.gather(task, return_exceptions=True)
                return True
            self._changed.clear()
            waiter = asyncio.create_task(self._changed.wait())
            stopper = asyncio.create_task(stop.wait())
            await asyncio.wait({task, waiter, stopper}, return_when=asyncio.FIRST_COMPLETED)
            waiter.cancel()
            stopper.cancel()
        return False


def _finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default
