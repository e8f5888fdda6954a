"""The setpoint streams: per vehicle, one attitude + thrust setpoint every 1/rate seconds.

Each setpoint is the plan the vehicle flies at that moment (`FleetState.plan_at`) plus feedback
on the measured state (`gcs.station.setpoints.compute_setpoint`); without a plan, or before the
start, the vehicle holds where the flight began. A stream ends when its session leaves the flown
states (lost, failsafe, end of flight); should it fail, the vehicle is put in hold rather than
left on its last setpoint (which MAVSDK would keep re-sending).

The planner certifies its separation with a tracking margin on top, for the tracking errors
of both vehicles of a pair: a vehicle farther than the whole margin from its plan (an
overloaded station feeding back stale states, a vehicle that cannot follow) is outside what is
certified whatever its neighbours do. Each such setpoint is counted in the log and warned
about, at most once per `LOG_PERIOD` for the whole fleet (a fleet flying beyond its margin
would otherwise write a line per vehicle).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable, Sequence

import numpy as np

from flightmath.log_throttle import Throttle
from gcs.station.fleet_state import FleetState
from gcs.station.log import StationLog
from gcs.station.loop_watchdog import LoopWatchdog
from gcs.station.setpoints import (
    AccelerationBiasEstimator,
    FeedbackGains,
    HoverThrustEstimator,
    compute_setpoint,
)
from gcs.vehicles.session import FLOWN_STATES

logger = logging.getLogger(__name__)

LOG_PERIOD = 5.0
"""[s] The beyond-the-margin warning is repeated at most once per this."""


class SetpointStreams:
    """Owns one setpoint task per vehicle.

    Args:
        fleet: States, plans and sessions.
        hover: Per vehicle, its hover thrust (estimate).
        gains: Tracking law.
        rate: Setpoints per second [Hz].
        estimate_hover_thrust: Refine the hover thrusts from the observed accelerations.
        log: Where the setpoints sent are recorded (from station time 0 on).
        clock: Monotonic clock [s] (the event loop's time base).
        time: Station time [s].
        watchdog: Fed at every setpoint computed (see gcs.station.loop_watchdog); started and
        stopped
            with the streams.
        biases: Per vehicle, an acceleration-bias observer whose estimate is taken off the
            commands (None: none).
        tracking_margin: [m] How far from its plan a vehicle may be within the planner's
            certificate (`StationConfig.tracking_margin`); beyond it a setpoint is counted in
            `log.beyond_tracking_margin` and warned about.
    """

    def __init__(
        self,
        fleet: FleetState,
        hover: Sequence[HoverThrustEstimator],
        gains: FeedbackGains,
        rate: float,
        estimate_hover_thrust: bool,
        log: StationLog,
        clock: Callable[[], float],
        time: Callable[[], float],
        watchdog: LoopWatchdog | None = None,
        biases: Sequence[AccelerationBiasEstimator] | None = None,
        tracking_margin: float = math.inf,
    ) -> None:
        self.fleet = fleet
        self.hover = hover
        self.gains = gains
        self.period = 1.0 / rate
        self.estimate = estimate_hover_thrust
        self.log = log
        self.clock = clock
        self.time = time
        self.watchdog = watchdog
        self.biases = biases
        self.tracking_margin = tracking_margin
        self._throttle = Throttle(logger, LOG_PERIOD, clock)
        self._running = 0  # streams not yet ended
        self._tasks: list[asyncio.Task[None]] = []

    def start(self) -> None:
        if self.watchdog is not None:
            self.watchdog.start()
        self._tasks = [
            asyncio.create_task(self._stream_safely(i), name=f"setpoints{i}")
            for i in range(self.fleet.size)
        ]

    def restart(self, i: int) -> None:
        """Stream vehicle i again, its session back in a flown state (an operator's resume);
        a stream of i still running (it ends at its next tick otherwise) just goes on."""
        name = f"setpoints{i}"
        self._tasks = [t for t in self._tasks if not t.done()]
        if not any(t.get_name() == name for t in self._tasks):
            self._tasks.append(asyncio.create_task(self._stream_safely(i), name=name))

    async def stop(self) -> None:
        if self.watchdog is not None:
            self.watchdog.stop()
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()

    def send(self, i: int) -> bool:
        """Compute and send vehicle i's setpoint for now; True when it was sent."""
        session = self.fleet.sessions[i]
        hover = self.hover[i]
        t = self.time()
        p, v = self.fleet.state_of(i)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
            held = self.fleet.hold_positions[i]
            p = held if held is not None else np.zeros(3)
            v = np.zeros(3)
        if self.estimate:
            hover.observe(session.telemetry.position_time, v)
        bias = None
        if self.biases is not None and t >= 0:  # from the start of the flight on
            bias = self.biases[i].observe(session.telemetry.position_time, v)
        sp = compute_setpoint(
            self.fleet.plan_at(i, t),
            t,
            p,
            v,
            hover.value,
            self.gains,
            hold_position=self.fleet.hold_positions[i],
            bias=bias,
        )
        if not session.send_attitude(sp.roll, sp.pitch, sp.yaw, sp.thrust):
            return False
        if self.estimate:
            hover.command(self.clock(), sp.thrust)
        if bias is not None and self.biases is not None:
            self.biases[i].command(session.telemetry.position_time, sp.acceleration)
        if t >= 0:
            self.log.setpoint_times[i].append(t)
            a = sp.acceleration
            self.log.commanded[i].append((float(a[0]), float(a[1]), float(a[2])))
            error = float(np.linalg.norm(sp.reference - p))
            self.log.tracking_errors[i].append(error)
            if error > self.tracking_margin:
                self.log.beyond_tracking_margin += 1
                self._throttle.warning(
                    "beyond margin",
                    "vehicle %d is %.2f m off its plan at t=%.2f s, beyond the %.2f m tracking "
                    "margin: its separation is not certified (an overloaded station, or a "
                    "vehicle that cannot follow: if it persists, raise [station] "
                    "tracking_margin)",
                    i, error, t, self.tracking_margin,
                )  # fmt: skip
        return True

    async def _stream(self, i: int) -> None:
        session = self.fleet.sessions[i]
        period = self.period
        next_tick = self.clock()
        watchdog = self.watchdog
        self._running += 1
        try:
            while session.state in FLOWN_STATES:
                if watchdog is not None:
                    watchdog.feed()
                self.send(i)
                next_tick += period
                delay = next_tick - self.clock()
                if delay < -period:  # fell behind: skip the missed ticks instead of bursting
                    next_tick = self.clock()
                    delay = 0.0
                await asyncio.sleep(max(delay, 0.0))
        finally:
            self._running -= 1
            if self._running == 0 and watchdog is not None:
                watchdog.idle()
        logger.info("vehicle %d: setpoint stream ended (%s)", i, session.state.value)

    async def _stream_safely(self, i: int) -> None:
        try:
            await self._stream(i)
        except asyncio.CancelledError:
            raise
        except Exception:
            logger.exception("vehicle %d: setpoint stream failed: holding it", i)
            self.fleet.on_stream_failed(i)
            try:
                await self.fleet.sessions[i].hold()
            except Exception:
                logger.exception("vehicle %d: hold after a failed stream failed too", i)
