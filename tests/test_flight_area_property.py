"""The flight area's guarantee and the fleet's progress on random fleets (issue 28), judged on
the flown motion by tests/flight_area_cases.py (its own sampler at 1 kHz and its own geometry:
no planner code): 2-12 drones in six layouts, every graph kind with and without a neighbour
cap, 0-60 % loss, close starts, waypoints, floors, ceilings, fences, speed limits, box and
cylinder obstacles.

Every flown sample stays above the floor, below the ceiling, inside the fence, outside every
obstacle's margin and within the speed limits; no pair comes closer than delta (or than it
started); no drone flies more than 2 m off its start-waypoints-goal path. Arrival is measured,
not asserted here (`hypothesis.event` shows it with --hypothesis-show-statistics): the fuzz
campaign (benchmarks/fuzz_flight_area.py) runs the same judge on hundreds of cases and the
README has its figures; not every case arrives within three times the straight-line time.
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
from flight_area_cases import (
    GRAPHS,
    LAYOUTS,
    LOSSES,
    PATH_BOUND,
    TOLERANCE,
    Case,
    CaseParams,
    draw_params,
    issue_head_on,
    issue_line_reversal,
    judge,
    make_case,
)
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from planner.mpc import fly_ideal
from planner.scenarios.scenario import parse_scenario

params = st.builds(
    CaseParams,
    seed=st.integers(0, 2**31 - 1),
    size=st.integers(2, 12),
    layout=st.sampled_from(LAYOUTS),
    graph=st.sampled_from(GRAPHS),
    capped=st.booleans(),
    loss=st.sampled_from(LOSSES),
    close_start=st.booleans(),
    waypoints=st.booleans(),
    ceiling=st.booleans(),
    fence=st.sampled_from(["none", "polygon", "box"]),
    speed=st.booleans(),
    obstacles=st.integers(0, 3),
)


def fly_and_judge(case: Case) -> None:
    logging.getLogger("planner").setLevel(logging.ERROR)
    scenario = parse_scenario(case.doc, source=case.doc["name"])
    flight = fly_ideal(scenario)
    verdict = judge(case, flight.t, flight.positions, flight.velocities, flight.accelerations)
    label = case.label
    assert verdict.area_failures() == [], label
    assert verdict.separation_excess <= TOLERANCE, label
    assert verdict.worst_off_path <= PATH_BOUND, (label, verdict.off_path)
    last = verdict.last_arrival
    event("arrived within 2x" if last <= case.budget(2.0) else
          "within 3x" if last <= case.budget(3.0) else "later or not")


@pytest.mark.slow
@settings(max_examples=6, deadline=None, derandomize=True, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@example(CaseParams(11, 9, "line-reversal", "complete", True, 0.6, False, False, True, "box",
                    True, 0))
@example(CaseParams(12, 8, "head-on", "none", False, 0.0, True, False, False, "polygon",
                    True, 2))
@example(CaseParams(13, 10, "grid-mirror", "sequence", False, 0.2, False, True, True, "none",
                    False, 1))
@example(CaseParams(14, 12, "random", "range", True, 0.4, True, False, False, "polygon",
                    True, 3))
@given(params)
def test_random_fleets_keep_their_area_and_arrive(p: CaseParams) -> None:
    fly_and_judge(make_case(p))


@pytest.mark.parametrize("case", [issue_head_on(), issue_line_reversal()],
                         ids=["head-on-pairs", "line-reversal"])
def test_the_issues_cases_stay_above_the_floor_and_arrive(case: Case) -> None:
    """Rebuilt from the issue: 12 drones in head-on pairs (one went down to z = -21.4 m) and a
    9-drone line reversal at 20 % loss (one left along (-1, -1, -1)); on 068f69a these go to
    z = -13.75 m and -12.0 m (benchmarks/fuzz_flight_area.py --issue --no-world)."""
    scenario = parse_scenario(case.doc, source=case.doc["name"])
    flight = fly_ideal(scenario)
    verdict = judge(case, flight.t, flight.positions, flight.velocities, flight.accelerations)
    assert verdict.floor_excess <= TOLERANCE and verdict.lowest_z >= case.world["floor"] - 1e-6
    assert verdict.worst_off_path <= PATH_BOUND, verdict.off_path
    assert np.isfinite(verdict.last_arrival), verdict.arrival  # every goal reached


def test_a_wedge_of_planes_does_not_send_a_drone_to_the_fence() -> None:
    """The fuzz campaign's seed 24 (6 drones swapping, range graph, 20 % loss, a cylinder on
    drone 4's way): its silent neighbours' planes and the cylinder's met in a thin wedge
    whose exact projection lay tens of metres off, and drone 4 flew 1.5 m west to the fence
    and the corridor's end, where it stayed (planner/admm/coordination.py `_unwedge`)."""
    case = make_case(draw_params(np.random.default_rng(24), 24))
    scenario = parse_scenario(case.doc, source=case.doc["name"])
    flight = fly_ideal(scenario)
    verdict = judge(case, flight.t, flight.positions, flight.velocities, flight.accelerations)
    assert verdict.area_failures() == []
    assert verdict.worst_off_path <= 1.0, verdict.off_path
    assert verdict.last_arrival <= case.budget(2.0), verdict.arrival
