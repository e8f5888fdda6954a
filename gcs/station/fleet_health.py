"""One fleet-wide health task: which vehicles are lost, which left offboard on their own.

Every `HEALTH_PERIOD` it looks at each session's telemetry: a vehicle silent for longer than
`lost_timeout` is lost; one the station put in offboard that reports another mode has taken
its failsafe (after its first OFFBOARD report, or `OFFBOARD_CONFIRM_TIMEOUT` after offboard
start, since the mode comes with the 1 Hz heartbeat). Either is reported once through the
callbacks; the session's state says which (LOST, FAILSAFE). A lost vehicle whose telemetry
comes back out of offboard (its own failsafe took it while its link was out) is then
reported as a failsafe, from where it is.
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from gcs.vehicles.session import LinkState, VehicleSession

logger = logging.getLogger(__name__)

HEALTH_PERIOD = 0.05
"""[s] Period of the health check."""
STALL_GRACE = 0.5
"""[s] After a stall of the station's loop no vehicle is judged lost for this long: telemetry
queued meanwhile (in the streamer process, frozen with it, too) arrives first."""
OFFBOARD_CONFIRM_TIMEOUT = 3.0
"""[s] After offboard start, the vehicle must report OFFBOARD within this (else: failsafe)."""

_UNWATCHED = (LinkState.IDLE, LinkState.CONNECTING, LinkState.STOPPED)


@dataclass
class _Watch:
    """What the health check remembers of one vehicle."""

    offboard_since: float = math.inf  # [s] first check that saw the session in OFFBOARD
    confirmed: bool = False  # it reported OFFBOARD since
    lost_at: float | None = None  # [s]
    back_reported: bool = False


class FleetHealth:
    """Watches `sessions` and reports lost vehicles and failsafes.

    Args:
        sessions: The fleet's vehicle sessions.
        lost_timeout: Telemetry silence [s] after which a vehicle is lost.
        clock: The sessions' clock [s].
        on_lost: Called with the session and its silence [s] once it is lost.
        on_failsafe: Called with the session and the mode it reports once it left offboard.
    """

    def __init__(
        self,
        sessions: Sequence[VehicleSession],
        lost_timeout: float,
        clock: Callable[[], float],
        on_lost: Callable[[VehicleSession, float], None],
        on_failsafe: Callable[[VehicleSession, str], None],
    ) -> None:
        self.sessions = sessions
        self.lost_timeout = lost_timeout
        self.clock = clock
        self.on_lost = on_lost
        self.on_failsafe = on_failsafe
        self._watch = [_Watch() for _ in sessions]
        self._last_check = math.nan
        self.stalls = 0
        self.longest_stall = 0.0
        """[s] The longest pause of the station's loop seen between two checks."""
        self.last_stall = (0.0, -math.inf)
        self._grace_until = -math.inf
        """(length [s], clock time it ended [s]) of the last pause of the station's loop."""

    def _back(self, session: VehicleSession, watch: _Watch, now: float) -> None:
        """A lost vehicle's telemetry is back. Out of offboard (its failsafe took it while
        its link was out), it is reported as a failsafe, from where it is now (whose it is,
        and whether it is taken back, is `on_failsafe`'s to say); still in offboard, it is
        looked at again at the next pass (its stream was released: its failsafe comes)."""
        mode = session.telemetry.flight_mode
        if not watch.back_reported:
            watch.back_reported = True
            logger.warning(
                "vehicle %d: telemetry is back after %.1f s, in %s", session.index,
                now - (watch.lost_at if watch.lost_at is not None else now), mode,
            )  # fmt: skip
        if mode not in ("OFFBOARD", "UNKNOWN"):
            watch.offboard_since = math.inf
            session.set_state(LinkState.FAILSAFE, f"telemetry back, in {mode}")
            self.on_failsafe(session, mode)

    async def run(self) -> None:
        """Check every `HEALTH_PERIOD` until cancelled."""
        while True:
            await asyncio.sleep(HEALTH_PERIOD)
            self.check(self.clock())

    def check(self, now: float) -> None:
        """One pass over the fleet at clock time `now` [s].

        A pass that comes more than half a `lost_timeout` after the previous one means the
        station's own loop stalled: the telemetry that arrived meanwhile is still queued, so
        silence then says nothing about the vehicles and the pass is skipped (once).
        """
        late = now - self._last_check
        self._last_check = now
        if late > HEALTH_PERIOD:
            self.longest_stall = max(self.longest_stall, late - HEALTH_PERIOD)
            if late > 2 * HEALTH_PERIOD:
                self.last_stall = (late - HEALTH_PERIOD, now)
        if late > self.lost_timeout / 2:
            self.stalls += 1
            self._grace_until = now + STALL_GRACE
            logger.warning(
                "health check %.2f s late (the station's loop stalled): telemetry queued "
                "meanwhile is read before any vehicle is judged lost",
                late,
            )
            return
        for session, watch in zip(self.sessions, self._watch):
            if session.state in _UNWATCHED:
                continue
            silence = now - session.telemetry.last_update
            if session.state is LinkState.LOST:
                if silence < self.lost_timeout:
                    self._back(session, watch, now)
                continue
            if silence > self.lost_timeout and now > self._grace_until:
                watch.lost_at = now
                session.set_state(LinkState.LOST, f"no telemetry for {silence:.2f} s")
                self.on_lost(session, silence)
                continue
            if session.state is not LinkState.OFFBOARD:
                watch.offboard_since = math.inf
                continue
            mode = session.telemetry.flight_mode
            if watch.offboard_since == math.inf:
                watch.offboard_since, watch.confirmed = now, False
            if mode == "OFFBOARD":
                watch.confirmed = True
            elif watch.confirmed or now - watch.offboard_since > OFFBOARD_CONFIRM_TIMEOUT:
                session.set_state(LinkState.FAILSAFE, f"vehicle switched to {mode}")
                self.on_failsafe(session, mode)
