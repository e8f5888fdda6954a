"""The warm-up: plans computed from the hovering states before the flight starts.

A cold planner is at its slowest and may only return fallbacks (hold) on its first round. As
the vehicles are at rest, the first plan is re-run from the same hovering states up to
`WARMUP_ROUNDS` times, until one has no fallback; each round names the previous round's plans
as flown (`ReplanRequest.flown`), so the planner warm starts from them and every round improves
on the last. The first replan in flight is then a warm one and makes its deadline.
"""

from __future__ import annotations

import logging

from gcs.station.replan import Replanner
from planner.protocol.plan import FleetPlan, Plan, ReplanRequest

logger = logging.getLogger(__name__)

WARMUP_ROUNDS = 4
"""Plans computed from the hovering states before the flight starts, until one has no fallback."""


async def warm_up(
    replanner: Replanner, rounds: int = WARMUP_ROUNDS, early: bool = True
) -> tuple[FleetPlan, ReplanRequest, float]:
    """The first plan (for t0 = 0), its request and its planning time [s]; all `rounds` of
    them without `early` (stations that plan together then run the same rounds)."""
    flown: tuple[Plan | None, ...] | None = None
    for warmup in range(rounds):
        request = replanner.build_request(0.0, flown=flown)
        result, elapsed = await replanner.plan(request)
        if early and not result.fallbacks:
            break
        if result.fallbacks:
            logger.info("warm-up plan %d: fallbacks for %d drones%s", warmup,
                        len(result.fallbacks), ", planning again" if warmup + 1 < rounds else "")
        flown = result.plans
    return result, request, elapsed
