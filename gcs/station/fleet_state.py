"""The fleet as the station sees it: states, the plans flown, and who has dropped out.

Positions [m] and velocities [m/s] are in the fleet frame (x north, y east, z up); times are
station times [s]. A vehicle drops out when it is lost (no telemetry), takes its failsafe
(leaves offboard by itself) or never enters offboard: it is no longer flown (`active` False),
never fought, and the others plan around it as an obstacle (`obstacles_at`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from gcs.config.vehicles import VehicleConfig
from gcs.station.log import LostEvent, StationLog
from gcs.streaming.plan_book import PlanBook
from gcs.vehicles.session import LinkState, VehicleSession
from planner.protocol.plan import Obstacle, Plan

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

REPORTING_OUT = (LinkState.FAILSAFE, LinkState.HOLD, LinkState.LANDING)
"""A vehicle out of the flight in these states (its failsafe, an operator's hold or land, a
failed stream's hold) still reports: it is planned around from where it is at each replan."""
MOVING_SPEED = 0.05
"""[m/s] A dropped vehicle faster than this is also planned around as coasting."""


class FleetState:
    """The sessions' states in the fleet frame, the plans flown, the vehicles dropped out.

    Args:
        sessions: One per vehicle.
        vehicles: Their configurations (local NED origin `offset`), same order.
        log: Where drop-outs are recorded.
        time: Station time [s].
        horizon: Planner horizon N (steps) of the obstacles.
        dt: Planner step [s].
        lost_coast: A dropped vehicle also coasts at its last velocity for this long [s].
        state_of: Vehicle i's fleet-frame position [m] and velocity [m/s], as the setpoint
            streamer maps them (`gcs.streaming.frame`; NaN without data).
        book: The plans flown; its changes reach the streamer's book.
    """

    def __init__(
        self,
        sessions: Sequence[VehicleSession],
        vehicles: Sequence[VehicleConfig],
        log: StationLog,
        time: Callable[[], float],
        horizon: int,
        dt: float,
        lost_coast: float,
        state_of: Callable[[int], tuple[Array, Array]],
        book: PlanBook,
    ) -> None:
        m = len(sessions)
        self.sessions = sessions
        self.vehicles = vehicles
        self.log = log
        self.time = time
        self.horizon = horizon
        self.dt = dt
        self.lost_coast = lost_coast
        self._state_of = state_of
        self.book = book
        self._active = np.ones(m, dtype=bool)
        # vehicles out of the plan: last position [m], velocity [m/s], time [s] of that state
        self.dropped: dict[int, tuple[Array, Array, float]] = {}

    @property
    def plans(self) -> list[Plan | None]:
        """The plans being flown (their staged successors not yet in force)."""
        return self.book.plans

    @property
    def pending(self) -> list[Plan | None]:
        """The plans staged: each flown from its t0 on."""
        return self.book.pending

    @property
    def hold_positions(self) -> list[Array | None]:
        return self.book.holds

    @property
    def size(self) -> int:
        return len(self.sessions)

    def active(self) -> npt.NDArray[np.bool_]:
        """Which vehicles the planner still flies, shape (M,) bool."""
        return self._active.copy()

    def any_active(self) -> bool:
        return bool(self._active.any())

    def state_of(self, i: int) -> tuple[Array, Array]:
        """Vehicle i's latest position [m] and velocity [m/s] in the fleet frame (NaN without
        data; see `gcs.streaming.frame`)."""
        return self._state_of(i)

    def states(self) -> tuple[Array, Array]:
        """All positions [m] and velocities [m/s], shape (M, 3) each."""
        pairs = [self.state_of(i) for i in range(self.size)]
        return np.array([p for p, _ in pairs]), np.array([v for _, v in pairs])

    def hold_here(self) -> None:
        """Hold every vehicle where it is until it has a plan."""
        positions, _ = self.states()
        for i, p in enumerate(positions):
            self.book.hold(i, p)

    # --- plans -------------------------------------------------------------------------------

    def flown(self) -> tuple[Plan | None, ...]:
        """What each vehicle flies once the staged plans have taken over."""
        return tuple(self.book.flown(i) for i in range(self.size))

    def stage(self, plans: Sequence[Plan | None]) -> None:
        """Stage new plans: each vehicle still flown switches to its plan at the plan's t0."""
        now = self.time()
        for i, plan in enumerate(plans):
            if plan is None or not self._active[i]:
                continue
            self.book.stage(i, plan, now)

    def plan_at(self, i: int, t: float) -> Plan | None:
        """The plan vehicle i flies at station time t [s] (None before the start: hold)."""
        return self.book.plan_at(i, t)

    def read(self, t_read: float, lead: float) -> tuple[Array, Array]:
        """The states read at `t_read` [s], as they will be at t0 = t_read + lead.

        Latency compensation: the planner needs up to `lead` [s] (the deadline), during which
        the vehicles keep flying their current plans. Each state is propagated along its
        current plan over `lead` (keeping its measured tracking offset), so the new plan starts
        where the vehicle will be when it takes over and the reference does not jump. Vehicles
        without data, or dropped out, are no longer active (held in place for the planner).
        """
        positions, velocities = self.states()
        t0 = t_read + lead
        for i, session in enumerate(self.sessions):
            if session.state in REPORTING_OUT and np.all(np.isfinite(positions[i])):
                # still reporting: planned around from where it is now
                self.dropped[i] = (positions[i].copy(), velocities[i].copy(), t_read)
        for i in range(self.size):
            finite = bool(np.all(np.isfinite(positions[i])) and np.all(np.isfinite(velocities[i])))
            if i in self.dropped or not finite:
                self._active[i] = self._active[i] and finite and i not in self.dropped
                if not finite:
                    held = self.hold_positions[i]
                    positions[i] = held if held is not None else 0.0
                    velocities[i] = 0.0
                continue
            if lead > 0:
                self.book.plan_at(i, t_read)  # a staged plan in force by now takes over
                plan = self.plans[i]
                if plan is None:
                    positions[i] = positions[i] + velocities[i] * lead
                else:
                    p_now, v_now, _ = plan.sample(t_read)
                    p_then, v_then, _ = plan.sample(t0)
                    positions[i] = positions[i] + (p_then - p_now)
                    velocities[i] = velocities[i] + (v_then - v_now)
        return positions, velocities

    def obstacles_at(self, t0: float) -> list[Obstacle]:
        """The vehicles that dropped out, as obstacles over the horizon starting at t0 [s]:
        each at its last known position, and (when it was moving) coasting at its last
        velocity for `lost_coast` seconds from its last telemetry."""
        obstacles: list[Obstacle] = []
        for p, v, t_last in self.dropped.values():
            obstacles.append(Obstacle.constant_velocity(p, v, self.horizon, self.dt, 0.0))
            coast = self.lost_coast
            if float(np.linalg.norm(v)) > MOVING_SPEED and coast > 0:
                elapsed = max(t0 - t_last, 0.0)
                start = p + v * min(elapsed, coast)
                remaining = max(coast - elapsed, 0.0)
                obstacles.append(
                    Obstacle.constant_velocity(start, v, self.horizon, self.dt, remaining)
                )
        return obstacles

    # --- vehicles that drop out --------------------------------------------------------------

    def _drop(self, i: int, since: float | None = None) -> tuple[Array, Array]:
        """Stop flying vehicle i; with `since` [s], plan around its current state from then."""
        p, v = self.state_of(i)
        self._active[i] = False
        self.book.clear(i)
        if since is not None and np.all(np.isfinite(p)):
            self.dropped[i] = (p.copy(), v.copy(), since)
        return p, v

    def set_aside(self, i: int) -> None:
        """The operator holds or lands vehicle i: no longer flown, planned around from now."""
        self._drop(i, since=self.time())

    def rejoin(self, i: int) -> None:
        """Vehicle i is flown again (an operator's resume, or back in offboard after a
        failsafe the station caused): it holds where it is until the next replan plans it
        (from its measured state: its committed motion is braking from it)."""
        p, _ = self.state_of(i)
        self.dropped.pop(i, None)
        self.book.clear(i)
        if np.all(np.isfinite(p)):
            self.book.hold(i, p)
        self._active[i] = True

    def on_lost(self, session: VehicleSession, silence: float) -> None:
        """Vehicle silent for `silence` [s]: planned around from its last known state."""
        i, now = session.index, self.time()
        p, v = self._drop(i, since=now - silence)
        event = LostEvent(i, now, now - silence, (p[0], p[1], p[2]), (v[0], v[1], v[2]))
        self.log.lost.append(event)
        logger.error(
            "vehicle %d LOST at t=%.2f s (no telemetry for %.2f s); last position %s: "
            "planning around it",
            i,
            now,
            silence,
            np.round(p, 3).tolist(),
        )
        session.release("lost")

    def on_failsafe(self, session: VehicleSession, mode: str, cause: str = "other") -> None:
        """Vehicle left offboard for `mode` (`cause`: "station", its failsafe after an outage
        of the station or its link; "other", anyone else's doing): reported, not fought;
        `read` plans around it."""
        i, now = session.index, self.time()
        self._drop(i)
        self.log.failsafes.append((i, now, mode, cause))
        why = (
            "its failsafe, the station's outage: resumed once the link is back"
            if cause == "station"
            else "not the station's doing: a pilot, another ground station or the autopilot"
        )
        logger.error(
            "vehicle %d left offboard for %s at t=%.2f s (%s): not fought, planning around it",
            i, mode, now, why,
        )  # fmt: skip
        session.release("failsafe")

    def on_outside_area(self, i: int, reason: str) -> None:
        """Vehicle i is outside the flight area at the start (gcs/station/area_check.py): it
        does not take off or get a setpoint; the others fly around where it is."""
        logger.error("vehicle %d is outside the flight area: %s; it does not take off (the "
                     "others plan around it)", i, reason)
        self.log.outside_area.append((i, reason))
        self._drop(i, since=self.time())
        self.sessions[i].set_state(LinkState.GROUNDED, "outside the flight area")

    def on_no_offboard(self, i: int, error: BaseException) -> None:
        """Vehicle i did not enter offboard: it stays in its own mode, the others fly around."""
        logger.error("vehicle %d did not enter offboard (%s): planned around", i, error)
        self._drop(i, since=self.time())
        self.sessions[i].release("no offboard")

    def on_stream_failed(self, i: int) -> None:
        """Vehicle i's setpoint stream failed (it is put in hold): no longer planned."""
        self._active[i] = False
