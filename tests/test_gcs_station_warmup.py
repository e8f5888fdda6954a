"""GroundStation's warm-up on virtual time: rounds from the hovering states, each warm started
from the last, until one has no fallback; with the real planner, the rounds improve."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from station_fakes import (
    ScriptedPlanner,
    fake_station,
    flown_round,
    line_scenario,
    wait_until,
)
from virtual_time import VirtualClock, run_virtual

from gcs.station.warmup import WARMUP_ROUNDS
from planner.agents.fleet import FleetPlanner
from planner.protocol.plan import FleetPlan, ReplanRequest
from planner.scenarios.scenario import load_scenario

SEED = Path(__file__).resolve().parents[1] / "config" / "scenarios" / "seed_custom.toml"


def test_warm_up_replans_from_the_hovering_states_until_a_plan_has_no_fallback() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner, fallbacks=(0, 1))

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            assert gcs.time() < 0.05
            assert [flown_round(gcs, i) for i in range(3)] == [2, 2, 2]
            assert all(f.mode == "OFFBOARD" for f in fakes)
            await wait_until(gcs, 0.55)
            await gcs.finish()

    run_virtual(main)
    warmups = planner.requests[:3]
    assert [r.round_id for r in warmups] == [0, 1, 2]
    assert planner.requests[3].t0 > 0.4  # the fourth request is the first in flight
    for request in warmups:
        assert request.t0 == 0.0
        assert np.allclose(request.positions, scenario.starts(), atol=1e-9)  # hovering
        assert np.allclose(request.velocities, 0.0)
    assert warmups[0].flown == (None, None, None)
    for k in (1, 2):  # each round warm starts from the previous round's plans
        flown = warmups[k].flown
        assert flown is not None
        assert all(p is q for p, q in zip(flown, planner.results[k - 1].plans))


def test_warm_up_gives_up_after_its_rounds_and_flies_the_last_plan() -> None:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner, fallbacks=tuple(range(WARMUP_ROUNDS + 1)))

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            assert flown_round(gcs, 0) == WARMUP_ROUNDS - 1
            await wait_until(gcs, 0.55)
            await gcs.finish()
        assert gcs.log.fallbacks >= scenario.size  # the flown warm-up plan is a fallback

    run_virtual(main)
    assert all(r.t0 == 0.0 for r in planner.requests[:WARMUP_ROUNDS])
    assert planner.requests[WARMUP_ROUNDS].t0 > 0.4


class InlinePlanner:
    """The real fleet planner, awaited on the loop (no thread: virtual time stays exact)."""

    def __init__(self, fleet: FleetPlanner) -> None:
        self.fleet = fleet
        self.requests: list[ReplanRequest] = []
        self.results: list[FleetPlan] = []

    async def start(self) -> None:
        return None

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        self.requests.append(request)
        self.results.append(self.fleet.plan(request))
        return self.results[-1]

    async def close(self) -> None:
        return None


def test_warm_up_rounds_of_the_real_planner_warm_start_and_converge() -> None:
    # Eight ADMM iterations are too few for the seed's case from cold (a fallback in round 0);
    # only warm starts carry the work of one round into the next, until a round has none.
    scenario = load_scenario(SEED, ["planner.max_iterations=8"])
    planner = InlinePlanner(FleetPlanner(scenario.planner))

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await gcs.finish()

    run_virtual(main)
    rounds = planner.results
    assert rounds[0].fallbacks and not rounds[-1].fallbacks
    assert 1 < len(rounds) < WARMUP_ROUNDS
    first = [np.stack([p.accelerations for p in r.plans if p is not None]) for r in rounds]
    for a, b in zip(first, first[1:]):
        assert np.abs(a - b).max() > 1e-3  # not the same plan again
    # The last round's plans are all full plans, certified (not merely less residual: a
    # round's residual may rise while its plans get past the others' committed ones).
    assert all(p.candidate == "full" and p.certified for p in rounds[-1].plans if p)
