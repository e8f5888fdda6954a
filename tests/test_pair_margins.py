"""Per-vehicle margins (`ReplanRequest.margins`): a pair keeps min_separation plus both of its
drones' margins, flown and certified, and only that pair is widened."""

from __future__ import annotations

import numpy as np
import pytest
from planner_problems import flown_min_distances, small_config

from planner.agents.fleet import FleetPlanner
from planner.protocol.plan import ReplanRequest


class Flight:
    """The ideal plant's flight from each round's plans (as planner.mpc.fly_ideal)."""

    def __init__(self, t: np.ndarray, fleet_plans: list) -> None:
        self.t, self.fleet_plans = t, fleet_plans


def fly(margins: np.ndarray | None, adjacency: np.ndarray,
        rounds: int = 12) -> tuple[np.ndarray, list]:
    """Two head-on swaps 3 m apart (drones 0-1 and 2-3), replanned every 0.5 s."""
    cfg = small_config(horizon=20)
    starts = np.array([[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0], [-1.0, 3.0, 1.0], [1.0, 3.0, 1.0]])
    goals = starts[[1, 0, 3, 2]]
    planner = FleetPlanner(cfg)
    pos, vel = starts.copy(), np.zeros((4, 3))
    plans = []
    for r in range(rounds):
        t0 = r * cfg.replan_period
        fp = planner.plan(ReplanRequest(r, t0, pos.copy(), vel.copy(), goals, adjacency,
                                        margins=margins))  # fmt: skip
        plans.append(fp)
        t1 = t0 + cfg.replan_period
        for i, plan in enumerate(fp.plans):
            pos[i], vel[i], _ = plan.sample(t1)
    return flown_min_distances(Flight(np.array([rounds * cfg.replan_period]), plans)), plans


@pytest.mark.parametrize("talking", [True, False], ids=["complete graph", "no edges"])
def test_a_vehicle_s_margin_widens_its_pairs_only(talking: bool) -> None:
    """In the ADMM's coupling (complete graph) and in the separating planes of drones that
    do not talk (no edges)."""
    cfg = small_config()
    delta = cfg.min_separation
    adjacency = ~np.eye(4, dtype=bool) if talking else np.zeros((4, 4), dtype=bool)
    plain, _ = fly(None, adjacency)
    assert delta <= plain[0, 1] < delta + 0.1 and delta <= plain[2, 3] < delta + 0.1
    widened, plans = fly(np.array([0.15, 0.05, 0.0, 0.0]), adjacency)
    # the pair of drones 0 and 1 keeps 0.2 m more on the flown motion, sampled at 1 kHz
    assert widened[0, 1] >= delta + 0.2 - 1e-6
    assert widened[2, 3] < delta + 0.1  # the other pair is not widened
    assert all(p.certified for fp in plans for p in fp.plans)
