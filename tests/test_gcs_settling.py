"""Each vehicle's steady-state error at its goal (gcs.tracking.settling), as the station
samples it (gcs.station.goal_watch) for its log, the live view and summary.json."""

from __future__ import annotations

import asyncio
import math

import numpy as np

from gcs.station.goal_watch import watch_goals
from gcs.station.log import StationLog
from gcs.tracking.settling import GoalSettling

GOAL = np.array([2.0, 1.0, 2.5])


def test_the_steady_state_error_at_the_goal() -> None:
    settling = GoalSettling(tolerance=0.05, window=3.0)
    for k in range(60):  # 6 s at 10 Hz: approaching for 2 s, then 0.02 m beside the goal
        t = k * 0.1
        offset = max(1.0 - t / 2.0, 0.0) + 0.02
        settling.observe(t, GOAL + [offset, 0.0, 0.0], GOAL)
        if t < 1.9:  # not there yet: no steady state
            assert math.isnan(settling.steady_state_error)
    assert settling.arrived is not None and 1.9 <= settling.arrived <= 2.0
    assert math.isclose(settling.steady_state_error, 0.02, abs_tol=1e-6)
    settling.observe(6.0, GOAL, GOAL + 1.0)  # a new goal: not there yet
    assert math.isnan(settling.steady_state_error) and settling.arrived is None


def test_a_waypoint_is_no_goal_and_a_lost_position_is_skipped() -> None:
    settling = GoalSettling(tolerance=0.05)
    settling.observe(0.0, GOAL, None)  # its target is a waypoint
    assert math.isnan(settling.steady_state_error)
    settling.observe(0.1, GOAL + 0.01, GOAL)
    settling.observe(0.2, np.full(3, np.nan), GOAL)  # no position (lost)
    assert math.isclose(settling.steady_state_error, math.sqrt(3) * 0.01, rel_tol=1e-9)


async def test_the_station_samples_each_vehicle_against_its_final_goal() -> None:
    """Vehicle 0 sits 0.03 m beside its goal, vehicle 1 flies to a waypoint: the log says
    0.03 m and None (what summary.json and the live view show)."""
    log = StationLog.for_fleet(2, goal_tolerance=0.05)
    clock = [0.0]

    def time() -> float:
        clock[0] += 0.1
        return clock[0]

    def state_of(i: int) -> tuple[np.ndarray, np.ndarray]:
        return GOAL + [0.0, 0.03 * (1 - i), 0.0], np.zeros(3)

    task = asyncio.create_task(
        watch_goals(log.settling, time, state_of, lambda i: GOAL if i == 0 else None, 0.001)
    )
    for _ in range(1000):  # bounded: until 4 s of its station time have been sampled
        await asyncio.sleep(0.001)
        if clock[0] >= 4.0:
            break
    task.cancel()
    await asyncio.gather(task, return_exceptions=True)
    assert clock[0] >= 4.0
    errors = log.steady_state_errors()
    assert errors[0] is not None and math.isclose(errors[0], 0.03, abs_tol=1e-9)
    assert errors[1] is None
