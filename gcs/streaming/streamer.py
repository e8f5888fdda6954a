"""The setpoint streamer: one loop that streams every vehicle's committed plan, 50 times a second.

Each tick it reads every vehicle's telemetry, maps it into the fleet frame
(`gcs.streaming.frame`), publishes it on the telemetry board (`gcs.streaming.board`, which the
station reads) and, for each vehicle it streams, sends the attitude + thrust setpoint of the
plan it flies at that instant (`gcs.streaming.plan_book`: the committed plan, its braking
tail, then rest) plus feedback on the measured state (`gcs.streaming.setpoints`), less the
vehicle's observed disturbance (`gcs.tracking.disturbance`: offset-free tracking). Without a
plan, or before the start, the vehicle holds where it was told to.

It runs where the station's stalls cannot stop it: in a process of its own that owns the
vehicle links (`gcs.streaming.process`), so a station frozen for seconds leaves every vehicle
on its committed plan; in tests with in-memory vehicles it runs in the station's loop.

Guards, each logged:
- the loop watchdog (`gcs.streaming.loop_watchdog`): a loop of its own that stops producing
  setpoints releases every stream (MAVSDK would go on re-sending the stale attitude), so the
  vehicles' own failsafe takes over;
- late telemetry: a state older than `DEAD_RECKONING` (a loaded machine delivers telemetry
  late) is carried along the vehicle's plan to now before the feedback (at its velocity where
  the plan began after the sample): the feedback on a stale position against the plan's
  present would push it on by its speed times the age;
  older than `STALE_RELEASE` the stream is released (a link out both ways, or a streamer too
  starved to hear its vehicles: nothing is flown blind; the vehicle's failsafe brakes, and
  the station resumes it when the link is back);
- the tracking margin: a vehicle farther from its plan than the planner's tracking margin is
  counted and warned about (at most once per `LOG_PERIOD`).

Times: `clock` is `time.monotonic` in the streamer's process; station time is
`clock() - t_start`.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Protocol

import numpy as np
import numpy.typing as npt

from flightmath.log_throttle import Throttle
from gcs.streaming.board import TelemetryBoard
from gcs.streaming.frame import VehicleFrame
from gcs.streaming.loop_watchdog import LoopWatchdog
from gcs.streaming.plan_book import PlanBook
from gcs.streaming.setpoints import (
    FeedbackGains,
    HoverThrustEstimator,
    Setpoint,
    compute_setpoint,
    setpoint_from_acceleration,
)
from gcs.tracking.disturbance import DisturbanceObserver
from gcs.tracking.prediction import Predictor
from gcs.vehicles.session import FLOWN_STATES, LinkState, VehicleSession
from planner.protocol.plan import Plan

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

LOG_PERIOD = 5.0
"""[s] A repeating warning (beyond the margin, stale telemetry) once per this at most."""
DEAD_RECKONING = 0.05
"""[s] A state older than this is carried along the plan to now (50 Hz telemetry: 2.5
samples)."""
STALE_RELEASE = 0.5
"""[s] A stream without fresh telemetry for this long is released (the vehicle's failsafe)."""
GAP = 0.15
"""[s] A pause in the loop, a stream or the telemetry longer than this is put on the board
(what tells a failsafe the station caused from a pilot's mode change)."""


def _by_lag(lags: tuple[float, ...]) -> list[tuple[float, list[int]]]:
    """The axes (indices) of each distinct lag [s]."""
    return [(lag, [k for k, x in enumerate(lags) if x == lag]) for lag in sorted(set(lags))]


class SetpointRecords(Protocol):
    """Where the setpoints sent are recorded (from station time 0 on)."""

    def add(self, i: int, t: float, acceleration: Array, offset: Array, beyond: bool,
            latency: float) -> None:
        """Vehicle i's setpoint at station time t [s]: commanded acceleration [m/s^2], its plan
        less where it was (3,) [m] (its norm, the tracking error), whether that is beyond the
        tracking margin, and how long after its telemetry sample arrived it was sent [s]."""


class Streamer:
    """Streams the setpoints of `sessions` from `book`.

    Args:
        sessions: The vehicles (links in the streamer's process).
        frames: Per vehicle, its fleet-frame mapping.
        book: The plans flown (the streamer's copy).
        board: Where states and stream health are published.
        gains: Tracking law.
        rate: Setpoints per second [Hz].
        estimate_hover_thrust: Refine the hover thrusts from the observed accelerations.
        hover: Per vehicle, its hover thrust (estimate).
        records: Where the setpoints sent are recorded.
        clock: Monotonic clock [s].
        stall_timeout: [s] the loop watchdog's (0: none).
        observers: Per vehicle, its disturbance observer (gcs.tracking.disturbance: offset-free
            tracking; None: none).
        tracking_margin: [m] beyond which a setpoint is counted and warned about.
        on_stall: Called (from the watchdog's thread) with the silence [s] after it released
            the streams.
        predictors: Per vehicle, its state predicted over its response lag
            (gcs.tracking.prediction: the feedback on that, against the plan then, instead of
            the lead; None: on the measured state).
    """

    def __init__(
        self,
        sessions: Sequence[VehicleSession],
        frames: Sequence[VehicleFrame],
        book: PlanBook,
        board: TelemetryBoard,
        gains: FeedbackGains,
        rate: float,
        estimate_hover_thrust: bool,
        hover: Sequence[HoverThrustEstimator],
        records: SetpointRecords,
        clock: Callable[[], float],
        stall_timeout: float = 0.0,
        observers: Sequence[DisturbanceObserver] | None = None,
        tracking_margin: float = math.inf,
        on_stall: Callable[[float], None] | None = None,
        predictors: Sequence[Predictor] | None = None,
    ) -> None:
        self.sessions = sessions
        self.frames = frames
        self.book = book
        self.board = board
        self.gains = gains
        self.period = 1.0 / rate
        self.estimate = estimate_hover_thrust
        self.hover = hover
        self.records = records
        self.clock = clock
        self.observers = observers
        self.tracking_margin = tracking_margin
        self.t_start = math.inf  # station time is -inf until the station sets it
        self.streaming = False
        self.on_stall = on_stall
        self.predictors = predictors
        self._predicted_gains = replace(gains, lead=0.0)
        self.watchdog = LoopWatchdog(stall_timeout, self._stalled) if stall_timeout > 0 else None
        self.longest_gap = 0.0  # [s] the loop's longest pause
        self._throttle = Throttle(logger, LOG_PERIOD, clock)
        m = len(sessions)
        self._last_tick = math.nan
        self._last_sent = [math.nan] * m
        self._last_sample = [-math.inf] * m
        self._released_stale = [False] * m
        self._task: asyncio.Task[None] | None = None

    # --- life -----------------------------------------------------------------------------

    def time(self) -> float:
        """Station time [s]."""
        return self.clock() - self.t_start

    def run(self) -> None:
        """Start the loop (states are published from now on; setpoints once `start_streams`)."""
        if self._task is None:
            self._task = asyncio.create_task(self._run(), name="setpoint-streamer")

    def start_streams(self) -> None:
        """Send setpoints to every vehicle in a flown state from the next tick on."""
        self.streaming = True
        if self.watchdog is not None:
            self.watchdog.start()

    def restart(self, i: int) -> None:
        """Vehicle i is streamed again after an operator's hold (its session back in a flown
        state: every tick streams those): the pause since its last setpoint is no gap in its
        stream (no outage of the station's, `gcs.station.recovery`)."""
        self._last_sent[i] = math.nan
        self._released_stale[i] = False

    async def stop_streams(self) -> None:
        """No more setpoints (the loop goes on publishing states)."""
        self.streaming = False
        if self.watchdog is not None:
            self.watchdog.stop()

    async def stop(self) -> None:
        await self.stop_streams()
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)

    def _stalled(self, silence: float) -> None:
        """The watchdog's thread: the loop has produced no setpoint for `silence` [s]. Every
        stream is released (MAVSDK stops re-sending its stale setpoint) so that each
        vehicle's own offboard-loss failsafe takes over."""
        for session in self.sessions:
            if session.state in FLOWN_STATES:
                session.release(f"setpoint streamer stalled for {silence:.2f} s")
        if self.on_stall is not None:
            self.on_stall(silence)

    # --- the loop ---------------------------------------------------------------------------

    async def _run(self) -> None:
        next_tick = self.clock()
        while True:
            try:
                self.tick()
            except Exception:  # one bad tick must not end every vehicle's stream
                self._throttle.error("tick", "setpoint streamer tick failed", exc_info=True)
            next_tick += self.period
            delay = next_tick - self.clock()
            if delay < -self.period:  # fell behind: skip the missed ticks instead of bursting
                next_tick = self.clock()
                delay = 0.0
            await asyncio.sleep(max(delay, 0.0))

    def tick(self) -> None:
        """Publish every vehicle's state; send the setpoints due."""
        now = self.clock()
        gap = now - self._last_tick
        self._last_tick = now
        if gap > GAP:
            self.longest_gap = max(self.longest_gap, gap)
            self.board.tick(now, gap)
        else:
            self.board.tick(now)
        sent = False
        for i, session in enumerate(self.sessions):
            tel = session.telemetry
            if tel.position_time > self._last_sample[i]:
                if tel.position_time - self._last_sample[i] > GAP and self._last_sample[i] > 0:
                    self.board.gap(i, "telemetry", tel.position_time - self._last_sample[i],
                                   tel.position_time)
                self._last_sample[i] = tel.position_time
            p, v = self.state(i)
            observer = self.observers[i] if self.observers is not None else None
            self.board.publish(i, tel, p, v, session.state.value)
            session.keepalive(now)
            if self.streaming and session.state in FLOWN_STATES:
                sent = self.send(i, p, v, now) or sent
            if observer is not None and observer.active and session.state is not LinkState.OFFBOARD:
                # a mode change (failsafe, hold, the end): it resumes without this estimate
                observer.reset(f"vehicle {session.state.value}")
            if self.predictors is not None and session.state not in FLOWN_STATES:
                self.predictors[i].reset()
            if self.streaming and session.state in FLOWN_STATES:
                pause = now - self._last_sent[i]
                if pause > GAP:  # still going on: released, or its sends refused
                    self.board.gap(i, "stream", pause, now)
        if sent and self.watchdog is not None:
            self.watchdog.feed()
        elif self.watchdog is not None:
            self.watchdog.idle()

    def state(self, i: int) -> tuple[Array, Array]:
        """Vehicle i's position [m] and velocity [m/s] in the fleet frame from its latest
        telemetry; with an observer on positions, its velocity (the one published, the
        planner's, and flown on)."""
        session = self.sessions[i]
        p, v = self.frames[i].state(session.telemetry)
        observer = self.observers[i] if self.observers is not None else None
        if observer is not None and observer.settings.from_positions:
            observer.observe_position(session.telemetry.position_time, p, v,
                                      session.state is LinkState.OFFBOARD)
            v = observer.velocity if observer.active else v
        return p, v

    def send(self, i: int, p: Array, v: Array, now: float) -> bool:
        """Vehicle i's setpoint for now from its state (p [m], v [m/s]); True if sent."""
        session = self.sessions[i]
        tel = session.telemetry
        measured = v  # before dead reckoning: the observer's sample at tel.position_time
        age = now - tel.position_time
        t = self.time()
        sampled = t  # when p and v hold: now once carried along the plan
        plan = self.book.plan_at(i, t)
        disturbance = None
        observer = self.observers[i] if self.observers is not None else None
        if observer is not None:
            # in offboard on these setpoints (a plan or a hold); any other mode resets it
            flying = session.state is LinkState.OFFBOARD
            if observer.settings.from_positions:  # observed in `tick`, v its velocity
                disturbance = observer.value
            else:
                disturbance = observer.observe(tel.position_time, measured, flying)
        measured_state = bool(np.all(np.isfinite(p)) and np.all(np.isfinite(v)))
        if not measured_state:
            held = self.book.holds[i]
            p = held if held is not None else np.zeros(3)
            v = np.zeros(3)
        elif age > STALE_RELEASE and tel.samples > 0:
            self._stale(i, age)
            return False
        elif age > DEAD_RECKONING:
            if plan is not None and plan.t0 <= t - age:
                # where it is now if it went on tracking its plan since the sample
                p_then, v_then, _ = plan.sample(t - age)
                p_now, v_now, _ = plan.sample(t)
                p, v = p + (p_now - p_then), v + (v_now - v_then)
            else:  # its plan began after the sample: at its sampled velocity
                p = p + v * age
        else:
            sampled = t - max(age, 0.0)  # p and v are as measured, `age` ago
        self._released_stale[i] = False
        hover = self.hover[i]
        if math.isfinite(tel.hover_thrust):  # the vehicle's own, where it reports one
            hover.adopt(tel.hover_thrust)
        if self.estimate:
            hover.observe(tel.position_time, v)
        predictor = self.predictors[i] if self.predictors is not None else None
        if predictor is None:
            sp = compute_setpoint(
                plan, t, p, v, hover.value, self.gains, hold_position=self.book.holds[i],
                disturbance=disturbance, sampled=sampled,
                ahead=self.book.ahead(i, t + self.gains.lead) if plan is not None else None,
            )
            reference = sp.reference
        else:  # the state when this setpoint acts, against the plan then (per lag)
            sp = self._predicted(i, predictor, plan, t, now, sampled, p, v, hover.value,
                                 disturbance)  # fmt: skip
            reference = sp.reference if plan is None else plan.sample(sampled)[0]
        if not session.send_attitude(sp.roll, sp.pitch, sp.yaw, sp.thrust):
            return False
        last = self._last_sent[i]
        if now - last > GAP:
            self.board.gap(i, "stream", now - last, now)
        self._last_sent[i] = now
        self.board.sent(i, now)
        if self.estimate:
            hover.command(now, sp.thrust)
        if observer is not None and observer.active:
            observer.command(now, sp.produces(hover.value))
        if predictor is not None:
            predictor.command(now, sp.produces(hover.value))
        if t >= 0 and measured_state:  # (no state: no tracking error to record)
            offset = reference - p
            error = float(np.linalg.norm(offset))
            beyond = error > self.tracking_margin
            self.records.add(i, t, sp.acceleration, offset, beyond,
                             self.clock() - tel.position_time)
            if beyond:
                self._throttle.warning(
                    "beyond margin",
                    "vehicle %d is %.2f m off its plan at t=%.2f s, beyond the %.2f m tracking "
                    "margin: its separation is not certified (an overloaded station, or a "
                    "vehicle that cannot follow: if it persists, raise [station] "
                    "tracking_margin)",
                    i, error, t, self.tracking_margin,
                )  # fmt: skip
        return True

    def _predicted(
        self, i: int, predictor: Predictor, plan: Plan | None, t: float, now: float,
        sampled: float, p: Array, v: Array, hover: float, disturbance: Array | None,
    ) -> Setpoint:
        """Vehicle i's setpoint on its state predicted over its lags: the horizontal axes'
        feedback on the state at now + their lag against the plan then, the vertical one's
        at its own lag (PX4's thrust acts before its attitude does)."""
        setpoint = None
        acceleration = np.zeros(3)
        for lag, axes in _by_lag(predictor.lags):
            p_then, v_then = predictor.predict(p, v, now - (t - sampled), now + lag, disturbance)
            then = self.book.ahead(i, t + lag) if plan is not None else None
            sp = compute_setpoint(
                plan if then is None else then, t + lag, p_then, v_then, hover,
                self._predicted_gains, hold_position=self.book.holds[i], disturbance=disturbance,
            )
            acceleration[axes] = sp.acceleration[axes]
            setpoint = sp if setpoint is None else setpoint
        assert setpoint is not None
        if len(set(predictor.lags)) == 1:
            return setpoint
        return setpoint_from_acceleration(t, acceleration, setpoint.reference, hover,
                                          self._predicted_gains)

    def _stale(self, i: int, age: float) -> None:
        """Vehicle i's telemetry is `age` [s] old, past STALE_RELEASE: its stream is released
        (once), so that MAVSDK's re-sending of the last attitude ends too."""
        if not self._released_stale[i]:
            self._released_stale[i] = True
            logger.error(
                "vehicle %d: no telemetry for %.2f s: setpoints stopped (no attitude is flown "
                "blind), its own failsafe brakes", i, age,
            )  # fmt: skip
            self.sessions[i].release(f"no telemetry for {age:.2f} s")

