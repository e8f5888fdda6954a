"""What happened during a flight: the station's log, read by summaries and tests."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from gcs.tracking.settling import GoalSettling, steady_state_errors


@dataclass(frozen=True)
class LostEvent:
    """A vehicle declared lost.

    Attributes:
        vehicle: Its index.
        t: Station time of the declaration [s].
        last_telemetry: Station time of its last telemetry [s].
        position: Last known position, fleet frame [m].
        velocity: Last known velocity, fleet frame [m/s].
    """

    vehicle: int
    t: float
    last_telemetry: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]


@dataclass
class StationLog:
    """What happened during a flight (for summaries and tests).

    Attributes:
        replans: Replans attempted (warm-up rounds included).
        plan_times: Wall time of each replan that made its deadline [s].
        iterations: ADMM iterations of each of those replans.
        fallbacks: Drones flying a fallback plan, summed over replans.
        uncertified: Drones flying a plan no certificate passed, summed over replans.
        messages_lost: Messages between the planner's agents that were lost.
        deadline_misses: Replans that missed their deadline (or were skipped because the
            previous one was still running).
        min_planned_separation: Smallest planned separation over the replans [m].
        lost: Vehicles declared lost.
        failsafes: (vehicle, station time [s], mode, cause) of vehicles that left offboard;
            cause "station" (its failsafe after the station's or the link's outage) or
            "other" (a pilot, another ground station, the autopilot's own checks).
        resumed: (vehicle, station time [s]) of vehicles put back in offboard after a
            failsafe the station caused (`gcs.station.recovery`).
        longest_stall: [s] the longest pause of the station's own loop and of the setpoint
            streamer's, {"station": s, "streamer": s}.
        setpoint_times: Per vehicle, station times of the setpoints sent [s].
        commanded: Per vehicle, commanded accelerations (fleet frame) [m/s^2], one per setpoint.
        tracking_errors: Per vehicle, |p_ref - p| at each setpoint [m].
        tracking_offsets: Per vehicle, p_ref - p at each setpoint (fleet frame) [m].
        late_plan_times: Planner wall time of the replans that missed their deadline [s].
        estimation_margin: Added to the planner's separation for estimation error [m]
            (`gcs.estimation.margin`), NaN before the flight.
        planner_restarts: Times a dead planner (worker process) was started again.
        stalls: Times the loop watchdog found the station stalled and stopped the streams.
        beyond_tracking_margin: Setpoints at which the vehicle was farther from its plan
            than the tracking margin (`gcs.streaming.streamer`).
        margins_widened: Times a vehicle's margin was widened from its measured tracking,
            and widest_margin the largest widening [m] (`gcs.tracking.margins`).
        setpoint_latencies: [s] from each telemetry sample's arrival to the setpoint computed
            from it (the first `gcs.streaming.host.LATENCY_SAMPLES`).
        outside_area: (vehicle, why) of the vehicles kept on the ground because they were
            outside the flight area at the start (`gcs.station.area_check`).
        operator_commands: (station time [s], command, vehicle, outcome) of each operator
            command carried out or refused per vehicle (`gcs.station.operator.commands`).
        settling: Per vehicle, its distance to its final goal once that is its target, and
            its steady-state error there (`gcs.tracking.settling`, sampled by
            `gcs.station.goal_watch`).
    """

    replans: int = 0
    plan_times: list[float] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    fallbacks: int = 0
    uncertified: int = 0
    messages_lost: int = 0
    deadline_misses: int = 0
    min_planned_separation: float = math.inf
    lost: list[LostEvent] = field(default_factory=list)
    failsafes: list[tuple[int, float, str, str]] = field(default_factory=list)
    resumed: list[tuple[int, float]] = field(default_factory=list)
    longest_stall: dict[str, float] = field(
        default_factory=lambda: {"station": 0.0, "streamer": 0.0}
    )
    setpoint_times: list[list[float]] = field(default_factory=list)
    commanded: list[list[tuple[float, float, float]]] = field(default_factory=list)
    tracking_errors: list[list[float]] = field(default_factory=list)
    tracking_offsets: list[list[tuple[float, float, float]]] = field(default_factory=list)
    late_plan_times: list[float] = field(default_factory=list)
    estimation_margin: float = math.nan
    planner_restarts: int = 0
    stalls: int = 0
    beyond_tracking_margin: int = 0
    margins_widened: int = 0
    widest_margin: float = 0.0
    setpoint_latencies: list[float] = field(default_factory=list)
    outside_area: list[tuple[int, str]] = field(default_factory=list)
    operator_commands: list[tuple[float, str, int, str]] = field(default_factory=list)
    settling: list[GoalSettling] = field(default_factory=list)

    @classmethod
    def for_fleet(cls, size: int, goal_tolerance: float = 0.05) -> StationLog:
        """An empty log with per-vehicle lists for `size` vehicles (`goal_tolerance` [m]: the
        mission's, for their arrival at their goals)."""
        return cls(
            setpoint_times=[[] for _ in range(size)],
            commanded=[[] for _ in range(size)],
            tracking_errors=[[] for _ in range(size)],
            tracking_offsets=[[] for _ in range(size)],
            settling=[GoalSettling(goal_tolerance) for _ in range(size)],
        )

    def steady_state_errors(self) -> list[float | None]:
        """Per vehicle, its steady-state error at its goal [m] (None: not arrived)."""
        return steady_state_errors(self.settling)
