"""GroundStation's replan loop on virtual time: plans take over at their deadline, a late plan
is never flown, a plan that never arrives leaves the fleet on its last plan, goals change."""

from __future__ import annotations

import numpy as np
import pytest
from station_fakes import (
    ScriptedPlanner,
    fake_station,
    flown_round,
    line_scenario,
    wait_until,
)
from virtual_time import VirtualClock, run_virtual

from gcs.station.replan import FINISH_BY, ITERATION_SHARE, MIN_SHARE, STALL_COST

PERIOD = 0.5  # line_scenario's replan period [s]
DEADLINE = 0.8 * PERIOD  # the default deadline_fraction [s]


def test_plans_take_over_at_their_deadline_from_propagated_states() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)
    measured: list[np.ndarray] = []

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            assert [flown_round(gcs, i) for i in range(3)] == [0, 0, 0]
            await wait_until(gcs, 1.0 - 1e-6)
            measured.append(gcs.state_of(0)[0])  # what the replan at t = 1.0 reads
            await wait_until(gcs, 1.0 + DEADLINE - 0.01)
            assert flown_round(gcs, 0) == 1  # round 2 (read at t = 1.0) is staged, not flown
            await wait_until(gcs, 1.0 + DEADLINE + 0.01)
            assert flown_round(gcs, 0) == 2
            await gcs.finish()
        request = planner.requests[2]
        assert np.isclose(request.t0, 1.0 + DEADLINE, atol=1e-6)
        # latency compensation: the state read at 1.0, moved along plan 1 to t0
        plan1 = planner.results[1].plans[0]
        assert plan1 is not None
        expected = measured[0] + plan1.sample(request.t0)[0] - plan1.sample(1.0)[0]
        assert np.allclose(request.positions[0], expected, atol=0.012)  # one 20 ms sample
        assert not np.allclose(request.positions[0], measured[0], atol=0.1)
        assert gcs.log.deadline_misses == 0
        assert gcs.log.late_plan_times == []
        # The agents are told to stop iterating in time to meet the deadline.
        assert request.iteration_budget == ITERATION_SHARE * DEADLINE

    run_virtual(main)


def test_the_iteration_budget_leaves_room_for_the_round_s_fixed_cost() -> None:
    # Rounds 3 and 4 take 0.30 s of which 0.10 s iterating: 0.20 s of fixed cost. Round 5
    # costs more than the deadline's FINISH_BY share outside its iterations.
    scenario = line_scenario()
    delays = {3: 0.30, 4: 0.30, 5: 0.39}
    planner = ScriptedPlanner(scenario.planner, delays=delays,
                              iterating={0: 0.0, 1: 0.0, 2: 0.0, 3: 0.10, 4: 0.10, 5: 0.0})

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 3.0 + 0.01)
            await gcs.finish()

    run_virtual(main)
    budgets = {r.round_id: r.iteration_budget for r in planner.requests}
    assert budgets[0] == ITERATION_SHARE * DEADLINE  # nothing measured yet
    assert abs(budgets[5] - (FINISH_BY * DEADLINE - 0.20)) < 0.02
    # after round 5 the fixed cost exceeds what the deadline leaves: the floor
    assert budgets[6] == MIN_SHARE * DEADLINE


def test_a_round_that_spanned_a_stall_does_not_starve_the_next_rounds_iterations() -> None:
    """Round 3 took 2 s (its planner frozen with the station): more than STALL_COST deadlines
    of fixed cost is a stall, not a cost, and the next rounds keep their budget (they would
    have had MIN_SHARE, and 24 drones planned from rest fell back every round)."""
    scenario = line_scenario()
    delays = {2: 0.30, 3: 2.0}
    planner = ScriptedPlanner(scenario.planner, delays=delays,
                              iterating={0: 0.0, 1: 0.0, 2: 0.10, 3: 0.10})

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 4.0 + 0.01)
            await gcs.finish()

    run_virtual(main)
    budgets = {r.round_id: r.iteration_budget for r in planner.requests}
    assert 2.0 > STALL_COST * DEADLINE
    after = [b for k, b in budgets.items() if k > 3]
    assert after and all(abs(b - (FINISH_BY * DEADLINE - 0.20)) < 0.02 for b in after), budgets


def test_a_late_plan_is_counted_logged_and_never_flown() -> None:
    scenario = line_scenario()
    late = DEADLINE + 0.05  # round 2 arrives 50 ms after its deadline, before the next replan
    planner = ScriptedPlanner(scenario.planner, delays={2: late})

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0 + late + 0.02)
            assert 2 in planner.results  # it did arrive...
            assert [flown_round(gcs, i) for i in range(3)] == [1, 1, 1]  # ...and is not flown
            await wait_until(gcs, 1.5 + DEADLINE + 0.01)
            assert [flown_round(gcs, i) for i in range(3)] == [3, 3, 3]
            await gcs.finish()
        assert gcs.log.deadline_misses == 1
        assert gcs.log.late_plan_times == [late]
        # round 3 warm starts from what was really flown: round 1, not the dropped round 2
        flown = planner.requests[3].flown
        assert flown is not None
        assert all(p is planner.results[1].plans[i] for i, p in enumerate(flown))
        assert len(gcs.log.plan_times) == len(planner.results) - 1

    run_virtual(main)


def test_a_plan_that_never_arrives_leaves_the_fleet_on_its_last_plan_then_holding() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner, never=(2,))

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 2.6)
            assert [flown_round(gcs, i) for i in range(3)] == [1, 1, 1]
            # due at 1.0 (missed), 1.5, 2.0, 2.5 (skipped: the planner is still busy)
            assert gcs.log.deadline_misses == 4
            assert [r.round_id for r in planner.requests] == [0, 1, 2]
            await wait_until(gcs, 5.0)  # plan 1 ended at 0.9 + 2.0 s: holding its end
            plan1 = planner.results[1].plans[0]
            assert plan1 is not None
            position, velocity = gcs.state_of(0)
            assert np.linalg.norm(position - plan1.positions[-1]) < 0.02
            assert np.linalg.norm(velocity) < 0.02
            assert [f.setpoints > 0 for f in fakes] == [True] * 3
            await gcs.finish()
        assert gcs.log.late_plan_times == []
        assert planner.closed

    run_virtual(main)


def test_a_goal_change_is_the_next_request_s_reference_and_is_flown_to() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)
    new_goal = np.array([0.0, -1.0, 1.5])

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.2)
            gcs.set_goal(0, new_goal)
            await wait_until(gcs, 8.0)
            position, _ = gcs.state_of(0)
            await gcs.finish()
        before, after = planner.requests[2], planner.requests[3]  # read at 1.0 and 1.5 s
        assert np.allclose(before.references[0], scenario.drones[0].goal)
        assert np.allclose(after.references[0], new_goal)
        assert np.allclose(after.references[1:], before.references[1:])
        assert np.allclose(gcs.mission.goal(0), new_goal)
        assert np.linalg.norm(position - new_goal) < 0.05

    run_virtual(main)


def test_a_failed_replan_is_a_miss_and_the_fleet_flies_on_its_previous_plans() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner, failures=(2,))

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0 + DEADLINE + 0.01)
            assert [flown_round(gcs, i) for i in range(3)] == [1, 1, 1]
            await wait_until(gcs, 1.5 + DEADLINE + 0.01)
            assert [flown_round(gcs, i) for i in range(3)] == [3, 3, 3]
            await gcs.finish()
        assert gcs.log.deadline_misses == 1
        assert gcs.log.late_plan_times == []

    run_virtual(main)


@pytest.mark.parametrize("widen", [True, False])
def test_a_vehicle_beyond_its_share_of_the_margin_widens_its_pairs_in_the_next_request(
    widen: bool,
) -> None:
    """Vehicle 1 measured 0.3 m off its plan (its share of the 0.1 m tracking margin is
    0.05 m): the next request's margins give its pairs about 0.31 m more (0.3 * 1.2 - 0.05,
    from the fleet's common offset), and the log counts it. With `widen_tracking_margin =
    false`, no margins."""
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner, widen_tracking_margin=widen)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 0.6)
            # across the line the fleet flies (the fakes lag their plans along it)
            gcs.log.tracking_offsets[1].append((0.0, 0.3, 0.0))
            await wait_until(gcs, 1.1)  # the replan at t = 1.0
            await gcs.finish()
            if widen:
                assert gcs.log.margins_widened >= 1 and gcs.log.widest_margin >= 0.31

    run_virtual(main)
    margins = planner.requests[-1].margins
    if not widen:
        assert all(r.margins is None for r in planner.requests)
        return
    assert margins is not None
    # (the fakes come up to 0.1 m off the scripted plans, which start at 0.5 m/s from rest:
    # vehicles 0 and 2 are widened by less)
    assert 0.31 <= margins[1] <= 0.36 and max(margins[0], margins[2]) <= 0.1, margins
    assert planner.requests[0].margins is None
