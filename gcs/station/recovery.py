"""Recovery: vehicles whose failsafe the station caused are put back in offboard, replanned from
where they are, once the link (or the station) is back.

Who caused a failsafe: a vehicle leaves offboard by itself for one of two reasons. Either its
setpoints stopped reaching it (the station froze, the streamer process stalled, the radio
dropped: its offboard-loss failsafe brakes), or someone else took it over (a pilot's switch,
another ground station's mode command, the autopilot's own battery or geofence action). The
streamer's board says which: a failsafe seen within `WINDOW` of a pause of the streamer's loop,
of that vehicle's setpoint stream, or of its telemetry, long enough to have fired it (the
vehicle's own offboard-loss timeout, read back from it, less `JITTER`; `LOSS_GAP` where the
timeout is not known), is the station's; one while setpoints and telemetry flowed, or after
only a shorter pause, is not, and is never overridden.

A failsafe can only be the station's if the vehicle is in the braking mode the station set
(Hold): one found in any other mode after an outage was switched there while it was out.
A station-caused failsafe is undone (`[station] resume_after_failsafe`, default true) once the
vehicle's telemetry is fresh, the streamer runs, the vehicle is still in the mode its failsafe
chose (a pilot who switched it since has it) and it has braked (slower than `RESUME_SPEED`):
it holds where it is, its setpoint stream starts again (`VehicleSession.resume`), it is put in
offboard and rejoins the plan, so the next replan plans it from where it is (until then the
others plan around it where it holds, as they did while it was out). Each step is logged; a
resumption that fails is tried again `ATTEMPTS` times at most.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from gcs.exceptions import GcsError
from gcs.station.fleet_state import FleetState
from gcs.station.log import StationLog
from gcs.vehicles.session import LinkState, VehicleSession

logger = logging.getLogger(__name__)

LOSS_GAP = 0.25
"""[s] A pause of the stream, the loop or the telemetry at least this long makes a failsafe
the station's, for a vehicle whose offboard-loss timeout is not known."""
JITTER = 0.15
"""[s] How much longer than a pause measured at the station the vehicle may have seen it
(transit jitter, its own check's period): a pause shorter than its timeout less this cannot
have fired its failsafe (a 0.28 s pause within the window of an operator's switch to Hold,
under load, once made that switch the station's and it was resumed)."""
MIN_GAP = 0.1
"""[s] ... and never less than this (a vehicle set to a very short timeout)."""
WINDOW = 5.0
"""[s] ... when it ended at most this long before the failsafe was seen."""
PERIOD = 0.1
"""[s] The recovery check's period."""
FRESH = 0.3
"""[s] Telemetry (and the streamer's tick) younger than this: the link is back."""
RESUME_SPEED = 0.3
"""[m/s] A vehicle is resumed once it has braked below this."""
STREAM_FIRST = 0.3
"""[s] Setpoints stream this long before offboard is asked for (PX4 needs > 2 Hz first)."""
ATTEMPTS = 3
"""Resumptions tried per failsafe."""

BRAKING_MODES = ("HOLD",)
"""What the failsafes the station sets fly, in the station's mode names (PX4 Hold, ArduCopter
BRAKE, our simulator's HOLD)."""
STATION = "station"
"""The cause of a failsafe the station's outage caused (`Recovery.cause`)."""
OTHER = "other"
"""The cause of a failsafe someone else caused (a pilot, another ground station, the
autopilot's own checks)."""


@dataclass
class _Out:
    """A vehicle out of offboard because of the station."""

    mode: str  # the mode its failsafe chose
    since: float  # [s] station time it was seen
    outage: float  # [s] the pause that caused it
    attempts: int = 0
    resuming: bool = False


class Recovery:
    """Classifies failsafes and resumes the station's.

    Args:
        sessions: The vehicles.
        fleet: The fleet state (rejoins a resumed vehicle).
        gaps: Vehicle i's stream health from the streamer's board
            (`gcs.streaming.board.TelemetryBoard.gaps`).
        log: Where resumptions are recorded.
        clock: Monotonic clock [s] (the board's times are on it).
        time: Station time [s].
        enabled: `[station] resume_after_failsafe`.
        station_stall: (length [s], clock time it ended [s]) of the station loop's last pause
            (`gcs.station.fleet_health.FleetHealth.last_stall`).
    """

    def __init__(
        self,
        sessions: Sequence[VehicleSession],
        fleet: FleetState,
        gaps: Callable[[int], dict[str, float]],
        log: StationLog,
        clock: Callable[[], float],
        time: Callable[[], float],
        enabled: bool = True,
        station_stall: Callable[[], tuple[float, float]] = lambda: (0.0, -float("inf")),
    ) -> None:
        self.sessions = sessions
        self.fleet = fleet
        self.gaps = gaps
        self.log = log
        self.clock = clock
        self.time = time
        self.enabled = enabled
        self.station_stall = station_stall
        self.on_resumed: Callable[[int], None] = lambda i: None
        """Called with each vehicle resumed (the station starts its iteration budget afresh)."""
        self.out: dict[int, _Out] = {}
        self._tasks: set[asyncio.Task[None]] = set()

    def cause(self, i: int) -> tuple[str, float]:
        """Who caused vehicle i's failsafe seen now: (`STATION` or `OTHER`, the outage [s])."""
        g = self.gaps(i)
        now = self.clock()
        outage = 0.0
        timeout = self.sessions[i].loss_timeout
        gap = LOSS_GAP if timeout is None else max(timeout - JITTER, MIN_GAP)
        pauses = [(g[f"{kind}_gap"], g[f"{kind}_gap_end"]) for kind in ("loop", "stream",
                                                                         "telemetry")]
        # the station's own loop: frozen with its streamer, it may wake before the streamer
        # has ticked and put its own pause on the board
        pauses.append(self.station_stall())
        # an outage still going on: a heartbeat (the mode) may come back before the next
        # position sample does
        stale = now - self.sessions[i].telemetry.position_time
        pauses.append((stale, now))
        for length, end in pauses:
            if length >= gap and now - end <= WINDOW:
                outage = max(outage, length)
        return (STATION if outage > 0 else OTHER), outage

    def on_failsafe(self, session: VehicleSession, mode: str) -> str:
        """Vehicle `session` left offboard for `mode`: its cause (and, if the station's, it
        is watched for resumption). Only the braking the station set (`BRAKING_MODES`) can
        be the station's: a vehicle found in another mode after an outage was switched there
        by someone while it was out."""
        cause, outage = self.cause(session.index)
        if mode not in BRAKING_MODES:
            cause = OTHER
        if cause == STATION:
            self.out[session.index] = _Out(mode, self.time(), outage)
        return cause

    async def run(self) -> None:
        """Check every `PERIOD` until cancelled (resumptions run as tasks of their own)."""
        try:
            while True:
                await asyncio.sleep(PERIOD)
                self.check()
        finally:
            for task in self._tasks:
                task.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)

    def check(self) -> None:
        if not self.enabled:
            return
        now = self.clock()
        for i, out in list(self.out.items()):
            session = self.sessions[i]
            if out.resuming or session.state is not LinkState.FAILSAFE:
                continue
            tel = session.telemetry
            if tel.flight_mode != out.mode:
                logger.warning(
                    "vehicle %d: switched from %s to %s after its failsafe: someone has it, it "
                    "is not resumed", i, out.mode, tel.flight_mode,
                )  # fmt: skip
                del self.out[i]
                continue
            tick = self.gaps(i)["tick"]
            if now - tel.last_update > FRESH or now - tick > FRESH:
                continue  # the link or the streamer is not back yet
            _, v = self.fleet.state_of(i)
            if not np.all(np.isfinite(v)) or float(np.linalg.norm(v)) > RESUME_SPEED:
                continue
            out.resuming = True
            task = asyncio.create_task(self._resume(i, out), name=f"resume{i}")
            self._tasks.add(task)
            task.add_done_callback(self._tasks.discard)

    async def _resume(self, i: int, out: _Out) -> None:
        session = self.sessions[i]
        p, _ = self.fleet.state_of(i)
        logger.warning(
            "vehicle %d: link back after its failsafe (%s at t=%.2f s, the station's: an outage "
            "of %.2f s): resuming it from where it is", i, out.mode, out.since, out.outage,
        )  # fmt: skip
        try:
            self.fleet.book.hold(i, p)
            await session.resume()
            await asyncio.sleep(STREAM_FIRST)
            await session.start_offboard()
        except (GcsError, OSError) as e:
            out.attempts += 1
            session.release("resumption failed")
            session.set_state(LinkState.FAILSAFE, f"resumption failed: {e}")
            if out.attempts >= ATTEMPTS:
                logger.error("vehicle %d: not resumed after %d attempts (%s): it stays out",
                             i, out.attempts, e)  # fmt: skip
                del self.out[i]
            else:
                logger.error("vehicle %d: resumption failed (%s): trying again", i, e)
                out.resuming = False
            return
        self.fleet.rejoin(i)
        self.on_resumed(i)
        del self.out[i]
        t = self.time()
        self.log.resumed.append((i, t))
        logger.warning(
            "vehicle %d resumed at t=%.2f s after %.2f s out: replanned from where it is", i, t,
            t - out.since,
        )  # fmt: skip

