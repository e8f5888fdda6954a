"""Safety under imperfect communication: lost messages of every kind, graphs that change each
replan, range graphs, close starts. Every check is on the flown motion, resampled at 1 kHz
(tests/planner_problems.py), never on the planner's own certificate; and every flight that
keeps delta must also get somewhere (a planner that always falls back and hovers keeps
delta too): its goals, or where they cannot all be reached in the time, a share of the way."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from planner_problems import committed_violations, flown_min_distances

from planner.mpc import fly_ideal
from planner.protocol.messages import Copies, Final, Hello, Trajectory
from planner.protocol.transport import InProcessTransport, LossyTransport
from planner.scenarios.scenario import Scenario, load_scenario, parse_scenario

TOL = 1e-6


def scenario(starts, goals, *, duration=10.0, delta=0.4, graph=None, **planner) -> Scenario:
    data = {
        "name": "test", "duration": duration,
        "planner": {"min_separation": delta, **planner},
        "graph": graph or {"kind": "complete"},
        "drones": [{"start": list(map(float, s)), "goal": list(map(float, g))}
                   for s, g in zip(starts, goals)],
    }
    return parse_scenario(data)


def pairings(m: int) -> list[list[list[int]]]:
    """The seed's varying_comm for m drones: each replan a different perfect matching."""
    out = []
    for shift in range(1, m):
        adj = np.zeros((m, m), int)
        for i in range(m):
            j = (shift - i) % m
            if j != i:
                adj[i, j] = adj[j, i] = 1
        out.append(adj.tolist())
    return out


def min_distance(flight) -> float:
    return float(flown_min_distances(flight).min())


def goal_errors(flight, sc: Scenario) -> np.ndarray:
    return np.linalg.norm(flight.positions[-1] - sc.goals(), axis=-1)


def progress(flight, sc: Scenario) -> np.ndarray:
    """Each drone's share of its way to its goal covered by the end (1: there; 0: where it
    started, as a planner that only hovers)."""
    way = np.linalg.norm(sc.starts() - sc.goals(), axis=-1)
    return 1.0 - goal_errors(flight, sc) / way


def rightly_certified(flight, sc: Scenario) -> bool:
    """Every plan flown as the round's new plan keeps its floor from the others' committed
    plans (planner_problems.committed_violations): `certified` checked on the motion."""
    return committed_violations(flight.fleet_plans, sc.starts(), sc.planner.min_separation) == []


class DropKind(InProcessTransport):
    """A link that loses every message of one kind."""

    def __init__(self, kind: type) -> None:
        super().__init__()
        self.kind = kind
        self.dropped = 0

    def send(self, msg, receivers) -> None:
        receivers = list(receivers)
        if isinstance(msg, self.kind):
            self.dropped += len(receivers)
            return
        super().send(msg, receivers)


SEED = load_scenario("config/scenarios/seed_custom.toml")


@pytest.mark.parametrize("kind", [Hello, Trajectory, Copies, Final])
def test_losing_every_message_of_one_kind_is_safe(kind: type) -> None:
    # Without any Final, every pair keeps to its separating planes, which a crossing pair
    # cannot pass (one drone of the seed's stays 1.04 m from its goal for 30 s): more time,
    # and most of the way rather than every goal.
    # Without Hellos each neighbour's is rebuilt from the request, linearised about its
    # committed plan rather than its own warm start: the rounds differ, and here drones 0 and
    # 2 meet head-on for 4 s (drone 0 arrives at 13.2 s, the others by 9.4 s).
    longer = kind in (Final, Hello)
    sc = parse_scenario({**_as_dict(SEED), "duration": 20.0}) if longer else SEED
    transport = DropKind(kind)
    flight = fly_ideal(sc, transport=transport)
    assert transport.dropped > 0
    assert min_distance(flight) >= sc.planner.min_separation - TOL
    plans = [p for fp in flight.fleet_plans for p in fp.plans]
    assert all(p.certified for p in plans) and rightly_certified(flight, sc)
    if kind is Hello:
        # Everything a Hello says is in the request: nothing is lost with it.
        assert sum(p.fallback for p in plans) <= 5
    if kind is Final:
        # 73% of the summed way here; 4 of 5 drones within 0.25 m
        assert progress(flight, sc).mean() >= 0.5
        assert np.sort(goal_errors(flight, sc))[-2] <= 0.25
    else:
        # a lost Trajectory or Copies leaves the last one in use: the goals all the same
        assert goal_errors(flight, sc).max() <= sc.goal_tolerance


@pytest.mark.parametrize("loss", [0.05, 0.1, 0.3])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_seed_scenario_under_random_loss(loss: float, seed: int) -> None:
    transport = LossyTransport(InProcessTransport(), loss, seed)
    flight = fly_ideal(SEED, transport=transport)
    assert transport.dropped > 0
    assert min_distance(flight) >= SEED.planner.min_separation - TOL
    assert all(p.certified for fp in flight.fleet_plans for p in fp.plans)
    assert rightly_certified(flight, SEED)
    # at 30% one drone of seed 2 is still 0.18 m away at 10 s (the 20 s test below: there)
    assert goal_errors(flight, SEED).max() <= (SEED.goal_tolerance if loss <= 0.1 else 0.25)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_ten_percent_loss_still_gets_there_within_20_s(seed: int) -> None:
    sc = parse_scenario({**_as_dict(SEED), "duration": 20.0})
    flight = fly_ideal(sc, transport=LossyTransport(InProcessTransport(), 0.1, seed))
    assert goal_errors(flight, sc).max() <= sc.goal_tolerance
    plans = [p for fp in flight.fleet_plans for p in fp.plans]
    assert sum(p.fallback for p in plans) <= 0.2 * len(plans)  # fallbacks stay the exception


def _as_dict(sc: Scenario) -> dict:
    return {
        "name": sc.name, "duration": sc.duration, "goal_tolerance": sc.goal_tolerance,
        "planner": {"min_separation": sc.planner.min_separation},
        "drones": [{"start": d.start.tolist(), "goal": d.goal.tolist()} for d in sc.drones],
    }


@pytest.mark.parametrize("m", [4, 5])
def test_seed_varying_comm_pairings(m: int) -> None:
    # Drones on a circle swapping to the antipode: every pair is in conflict, and each talks
    # only one replan in m - 1.
    angle = 2 * np.pi * np.arange(m) / m
    starts = np.stack([1.2 * np.cos(angle), 1.2 * np.sin(angle), np.ones(m)], axis=1)
    sc = scenario(starts, -starts * [1, 1, 0] + [0, 0, 1], duration=16.0, delta=0.5,
                  graph={"kind": "sequence", "sequence": pairings(m)})
    flight = fly_ideal(sc)
    assert min_distance(flight) >= 0.5 - TOL
    if m == 4:
        assert goal_errors(flight, sc).max() <= sc.goal_tolerance
    else:
        # Five through one point, each pair talking one round in four: one drone is there
        # and the others 1.3-1.8 m of 2.4 m away at 16 s (all within 0.5 m at 32 s).
        assert progress(flight, sc).mean() >= 0.4


def test_the_seed_sequence_scenario_keeps_delta() -> None:
    sc = load_scenario("config/scenarios/seed_sequence.toml")
    flight = fly_ideal(sc)
    assert min_distance(flight) >= sc.planner.min_separation - TOL
    assert goal_errors(flight, sc).max() <= sc.goal_tolerance


def test_a_graph_that_toggles_between_linked_and_empty() -> None:
    linked = [[0, 1], [1, 0]]
    empty = [[0, 0], [0, 0]]
    sc = scenario([[-2, 0, 1], [2, 0.05, 1]], [[2, 0, 1], [-2, 0.05, 1]], duration=16.0,
                  graph={"kind": "sequence", "sequence": [linked, empty]})
    flight = fly_ideal(sc)
    assert min_distance(flight) >= sc.planner.min_separation - TOL
    assert goal_errors(flight, sc).max() < 0.2


@pytest.mark.parametrize("comm_range", [1.0, 2.0, 3.0])
def test_head_on_pairs_under_range_graphs(comm_range: float) -> None:
    sc = scenario([[-3, 0, 1], [3, 0, 1]], [[3, 0, 1], [-3, 0, 1]], duration=20.0,
                  graph={"kind": "range", "range": comm_range})
    flight = fly_ideal(sc)
    assert min_distance(flight) >= sc.planner.min_separation - TOL
    assert goal_errors(flight, sc).max() < 0.2  # and they do pass each other


def test_sixteen_random_drones_under_a_range_graph() -> None:
    rng = np.random.default_rng(7)
    starts = _spread(rng, 16, 6.0, 0.9)
    goals = _spread(rng, 16, 6.0, 0.9)
    sc = scenario(starts, goals, duration=12.0, delta=0.6,
                  graph={"kind": "range", "range": 3.0})
    flight = fly_ideal(sc)
    assert min_distance(flight) >= 0.6 - TOL
    assert goal_errors(flight, sc).max() <= sc.goal_tolerance


def test_a_swap_through_one_point_with_two_neighbours_each() -> None:
    """Every path of the circle swap crosses the centre; each drone talks to its two nearest
    only, and loses a tenth of that: the rest are planned as drones it does not talk to.
    (Without the loss, a singular coordination step taken for a solution once sent drones
    of this flight 20 m away.)"""
    sc = load_scenario("config/scenarios/circle8_swap.toml",
                       ["graph.max_neighbours=2", "network.loss=0.1"])
    transport = LossyTransport(InProcessTransport(), sc.network.loss, sc.network.seed)
    flight = fly_ideal(sc, transport=transport)
    assert min_distance(flight) >= sc.planner.min_separation - TOL
    assert goal_errors(flight, sc).max() <= sc.goal_tolerance


def _spread(rng, m: int, size: float, gap: float) -> np.ndarray:
    """m points in a size-wide box, pairwise at least gap apart."""
    out: list[np.ndarray] = []
    while len(out) < m:
        p = rng.uniform([0, 0, 0.5], [size, size, 2.5])
        if all(np.linalg.norm(p - q) >= gap for q in out):
            out.append(p)
    return np.stack(out)


def test_graph_none_is_the_seeds_demonstration() -> None:
    sc = load_scenario("config/scenarios/seed_no_comm.toml")
    assert min_distance(fly_ideal(sc)) < sc.planner.min_separation  # they ignore each other


def test_a_close_start_never_gets_closer_and_separates() -> None:
    sc = scenario([[0, 0, 1], [0.25, 0, 1], [3, 0, 1]], [[0.25, 0, 1], [0, 0, 1], [3, 1, 1]],
                  duration=16.0, delta=0.5)
    flight = fly_ideal(sc)
    d = flown_min_distances(flight)
    assert d[0, 1] >= 0.25 - TOL
    assert min(d[0, 2], d[1, 2]) >= 0.5 - TOL
    final = np.linalg.norm(flight.positions[-1, 0] - flight.positions[-1, 1])
    assert final >= 0.5 - TOL
    # drone 2 gets there; 0 and 1 as near their goals (0.25 m apart) as 0.5 m apart lets
    # them, and stay there: their targets cannot both be reached, so neither steps aside
    # (planner/agents/progress.py `shared_target`; it swung them round each other every 6 s)
    errors = goal_errors(flight, sc)
    assert errors[2] <= sc.goal_tolerance
    late = flight.t >= 6.0
    held = np.linalg.norm(flight.positions[late, :2] - sc.goals()[None, :2], axis=-1)
    assert held.max() <= 0.2


def test_a_pair_starting_at_delta_never_goes_below_it() -> None:
    sc = scenario([[0, 0, 1], [0.5, 0, 1]], [[0.5, 0, 1], [0, 0, 1]], duration=12.0, delta=0.5)
    flight = fly_ideal(sc)
    assert min_distance(flight) >= 0.5 - TOL
    assert goal_errors(flight, sc).max() <= sc.goal_tolerance


@st.composite
def fleets(draw):
    m = draw(st.integers(2, 4))
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    delta = draw(st.sampled_from([0.4, 0.5, 0.6]))
    starts = _spread(rng, m, 3.0, delta)
    goals = _spread(rng, m, 3.0, delta)
    mats = []
    for _ in range(draw(st.integers(1, 3))):
        adj = np.zeros((m, m), int)
        for i, j in itertools.combinations(range(m), 2):
            adj[i, j] = adj[j, i] = int(rng.random() < 0.5)
        mats.append(adj.tolist())
    loss = draw(st.sampled_from([0.0, 0.1, 0.3, 0.6]))
    cap = draw(st.sampled_from([0, 1, 2]))  # 0: every link of the sequence
    return starts, goals, delta, mats, loss, cap, draw(st.integers(0, 1000))


@pytest.mark.slow
@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(fleets())
def test_random_fleets_graphs_and_loss_keep_delta(case) -> None:
    """~0.2 s an example, ~20 s in all."""
    starts, goals, delta, mats, loss, cap, seed = case
    sc = scenario(starts, goals, duration=5.0, delta=delta,
                  graph={"kind": "sequence", "sequence": mats, "max_neighbours": cap})
    transport = LossyTransport(InProcessTransport(), loss, seed)
    flight = fly_ideal(sc, transport=transport)
    assert min_distance(flight) >= delta - TOL
    assert all(p.certified for fp in flight.fleet_plans for p in fp.plans)
    assert rightly_certified(flight, sc)
    # Up to 3 m to go in 5 s: each drone at least 40 % of its way (a planner that hovers: 0).
    # 100 examples gave at least 68 % before the flight area's rows (corridor, braking tails)
    # joined the prediction, 49.8 % at worst since (a partial graph, delta 0.6): see issue 28.
    assert progress(flight, sc).min() >= 0.4


def test_a_jammed_dense_swap_unjams() -> None:
    # At 0.45 m (what the station plans with) the 24-drone sphere swap jams at its centre if
    # nobody steps aside: each stopped drone blocks the others' committed plans.
    sc = load_scenario("config/scenarios/sphere24_swap.toml", ["planner.min_separation=0.45"])
    flight = fly_ideal(sc)
    assert goal_errors(flight, sc).max() <= sc.goal_tolerance
    assert float(flown_min_distances(flight, rate=200.0).min()) >= 0.45 - TOL


def test_the_committed_plan_check_catches_a_tampered_plan() -> None:
    """`rightly_certified` can be false: drone 0's plan of round 1 replaced by drone 1's
    (flown as its new plan, it starts where drone 1's committed plan is)."""
    sc = parse_scenario({**_as_dict(SEED), "duration": 3.0})
    flight = fly_ideal(sc)
    assert rightly_certified(flight, sc)
    plans = list(flight.fleet_plans)
    tampered = dataclasses.replace(plans[1].plans[1], drone=0, candidate="full")
    plans[1] = dataclasses.replace(plans[1], plans=(tampered, *plans[1].plans[1:]))
    found = committed_violations(plans, sc.starts(), sc.planner.min_separation)
    assert [(r, i, j) for r, i, j, _ in found] == [(1, 0, 1)]
