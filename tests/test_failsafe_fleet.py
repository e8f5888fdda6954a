"""The fleet stays apart when any vehicles switch to their failsafe braking, at any instants,
all at once included (issue 23): random fleets, graphs and loss, close starts and fast head-on
pairs, flown on the ideal plant until the station stops at a random instant; then every vehicle
flies its committed plan to rest, and a random subset switches to the braking of its envelope
at random instants after that (the fine simulation of tests/failsafe_motion.py, with PX4's
return to the switch altitude or not). The flown motion is sampled every 5 ms and checked with
flightmath/separation.py, not with the certificate."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from failsafe_motion import H, brake
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from flightmath.separation import min_pairwise_distance
from planner.admm.model import DoubleIntegrator, brake_inputs
from planner.config import SIMULATOR_HOLD, BrakingEnvelope
from planner.mpc import fly_ideal
from planner.protocol.plan import Plan
from planner.protocol.transport import InProcessTransport, LossyTransport
from planner.scenarios.scenario import Scenario, parse_scenario

SAMPLE = 5e-3
"""[s] Sampling of the flown motion after the station stops (the fine simulation's 0.5 ms,
every tenth)."""
TOL = 3e-3
"""[m] The fine simulation's own error (under 1.5 mm) and the sampling's."""
AFTER = 6.0
"""[s] How long the motion is followed after the station stops (every motion is at rest)."""


def scenario(starts, goals, delta, graph, loss, seed, failsafe, duration) -> Scenario:
    return parse_scenario({
        "name": "failsafe", "duration": duration,
        "planner": {"min_separation": delta},
        "graph": graph, "network": {"loss": loss, "seed": seed},
        "failsafe": failsafe,
        "drones": [{"start": list(map(float, s)), "goal": list(map(float, g))}
                   for s, g in zip(starts, goals)],
    })


def committed(plan: Plan, max_acc: float, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """Position, velocity, acceleration (len(t), 3) of a plan flown to rest: its samples, then
    braking at max_acc per axis from its last state (the committed tail), zero-order hold."""
    T, n = plan.dt, plan.horizon
    extra = 120
    u = brake_inputs(plan.velocities[-1], extra, T, max_acc)
    p, v = DoubleIntegrator(T).simulate(plan.positions[-1], plan.velocities[-1], u)
    P = np.vstack([plan.positions, p[1:]])
    V = np.vstack([plan.velocities, v[1:]])
    A = np.vstack([plan.accelerations, u])
    tau = np.clip(t - plan.t0, 0.0, (n + extra) * T - 1e-9)
    k = (tau / T).astype(int)
    s = (tau - k * T)[:, None]
    return P[k] + V[k] * s + 0.5 * A[k] * s * s, V[k] + A[k] * s, A[k]


def plans_at(flight, size: int, t_stop: float) -> list[Plan]:
    """The plan each drone flies at t_stop [s] (the last one it got by then)."""
    plans: list[Plan | None] = [None] * size
    for fp in flight.fleet_plans:
        if fp.plans and all(p is None or p.t0 <= t_stop + 1e-9 for p in fp.plans):
            plans = [p or q for p, q in zip(fp.plans, plans)]
    assert all(p is not None for p in plans)
    return plans  # type: ignore[return-value]


def flown_after_stop(flight, sc: Scenario, envelope: BrakingEnvelope,
                     events: list[tuple[float, dict[int, float]]],
                     back: bool) -> list[np.ndarray]:
    """For each (t_stop, switch) of `events`, the positions (K, M, 3) from t_stop on: each
    drone on the plan it flies at t_stop, to rest, drone i of `switch` braking from its switch
    instant switch[i] on (all the brakings simulated at once)."""
    grids, rows, states = [], [], []
    for t_stop, switch in events:
        t = t_stop + np.arange(int(AFTER / SAMPLE) + 1) * SAMPLE
        plans = plans_at(flight, sc.size, t_stop)
        out = np.stack([committed(p, sc.planner.max_acc, t)[0] for p in plans], axis=1)
        grids.append((t, out))
        for i, t_s in switch.items():
            state = committed(plans[i], sc.planner.max_acc, np.array([t_s]))
            states.append([x[0] for x in state])
            rows.append((len(grids) - 1, i, t_s))
    if states:
        p, v, a = (np.stack(x) for x in zip(*states))
        x = brake(envelope, p, v, a, AFTER + 0.1, back_to_altitude=back)  # (K, B, 3)
        for b, (g, i, t_s) in enumerate(rows):
            t, out = grids[g]
            late = t >= t_s
            idx = np.rint((t[late] - t_s) / H).astype(int)
            out[late, i] = x[np.clip(idx, 0, x.shape[0] - 1), b]
    return [out for _, out in grids]


def spread_apart(rng: np.random.Generator, m: int, box: float, gap: float) -> np.ndarray:
    points: list[np.ndarray] = []
    while len(points) < m:
        p = rng.uniform(-box, box, 3) * np.array([1.0, 1.0, 0.4]) + np.array([0, 0, 2.0])
        if all(np.linalg.norm(p - q) >= gap for q in points):
            points.append(p)
    return np.array(points)


@st.composite
def cases(draw: st.DrawFn):
    rng = np.random.default_rng(draw(st.integers(0, 2**16)))
    m = draw(st.integers(2, 4))
    delta = draw(st.sampled_from([0.4, 0.5]))
    kind = draw(st.sampled_from(["spread", "close", "head-on", "crossing"]))
    starts = spread_apart(rng, m, 2.0, delta)
    goals = spread_apart(rng, m, 2.0, delta)
    if kind == "close":  # the first pair starts closer than delta
        starts[1] = starts[0] + rng.normal(size=3) / np.sqrt(3) * delta * 0.6
    elif kind == "head-on":  # the first pair swaps 3 to 5 m apart, fast, lanes a little apart
        half, lane = rng.uniform(1.5, 2.5), rng.uniform(0.0, 0.5)
        starts[0], starts[1] = np.array([-half, 0, 2.0]), np.array([half, lane, 2.0])
        goals[0], goals[1] = np.array([half, 0, 2.0]), np.array([-half, lane, 2.0])
    elif kind == "crossing":  # the first pair's paths cross at right angles, near together
        a, b = rng.uniform(1.5, 2.5), rng.uniform(1.5, 2.5)
        starts[0], goals[0] = np.array([-a, 0, 2.0]), np.array([a, 0, 2.0])
        starts[1], goals[1] = np.array([0, -b, 2.0]), np.array([0, b, 2.0])
    mats = []
    for _ in range(draw(st.integers(1, 2))):
        adj = np.zeros((m, m), int)
        for i, j in itertools.combinations(range(m), 2):
            adj[i, j] = adj[j, i] = int(rng.random() < 0.7)
        mats.append(adj.tolist())
    graph = draw(st.sampled_from([{"kind": "complete"},
                                  {"kind": "sequence", "sequence": mats}]))
    loss = draw(st.sampled_from([0.0, 0.1, 0.3]))
    t_stop = draw(st.floats(0.3, 5.0))
    together = draw(st.booleans())
    subset = [i for i in range(m) if together or rng.random() < 0.6] or [0]
    switch = {i: t_stop + (0.0 if together else float(rng.uniform(0.0, 2.5))) for i in subset}
    envelope = draw(st.sampled_from([SIMULATOR_HOLD,
                                     dataclasses.replace(SIMULATOR_HOLD, delay=0.3, jerk=8.0)]))
    return (starts, goals, delta, graph, loss, int(rng.integers(0, 1000)), t_stop, switch,
            envelope, draw(st.booleans()))


def fly_and_switch(case, modelled: bool):
    starts, goals, delta, graph, loss, seed, t_stop, switch, env, back = case
    failsafe = {"kind": "simulator", **{f.name: getattr(env, f.name)
                                         for f in dataclasses.fields(env)}}
    sc = scenario(starts, goals, delta, graph, loss, seed,
                  failsafe if modelled else {"kind": "none"}, t_stop)
    flight = fly_ideal(sc, transport=LossyTransport(InProcessTransport(), loss, seed))
    after = flown_after_stop(flight, sc, env, [(t_stop, switch)], back)[0]
    start = np.linalg.norm(starts[:, None] - starts[None], axis=-1)
    return flight, after, start, delta


def margin(after: np.ndarray, start: np.ndarray, delta: float) -> float:
    """Smallest excess [m] of the flown distances over each pair's floor: delta, or for a pair
    that started closer than delta (at rest), its start distance."""
    worst = np.inf
    for i, j in itertools.combinations(range(after.shape[1]), 2):
        d = float(min_pairwise_distance(after[:, [i, j]]).min())
        worst = min(worst, d - min(delta, float(start[i, j])))
    return worst


@settings(max_examples=14, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(cases())
def test_any_vehicles_switching_at_any_instants_keep_the_separation(case) -> None:
    flight, after, start, delta = fly_and_switch(case, modelled=True)
    assert margin(after, start, delta) >= -TOL
    # Before the stop too (flown on the planning model itself).
    assert margin(flight.positions, start, delta) >= -1e-6


HEAD_ON = (np.array([[-1.5, 0.0, 2.0], [1.5, 0.3, 2.0]]),
           np.array([[1.5, 0.0, 2.0], [-1.5, 0.3, 2.0]]))


@pytest.mark.parametrize("modelled", [False, True])
def test_a_fast_head_on_pair_whose_failsafes_fire_as_they_meet(modelled: bool) -> None:
    """Today's certificate (the failsafe not modelled) lets a fast head-on pair plan to pass
    just over delta apart; one that switches as they meet flies on for its delay and brakes
    into the other's way. With the failsafe modelled they keep the separation, whichever
    switches whenever."""
    starts, goals = HEAD_ON
    failsafe = {"kind": "simulator"} if modelled else {"kind": "none"}
    sc = scenario(starts, goals, 0.4, {"kind": "complete"}, 0.0, 0, failsafe, 3.0)
    flight = fly_ideal(sc)  # one flight: the station stops at any instant of it
    start = np.linalg.norm(starts[:, None] - starts[None], axis=-1)
    events = [(float(t), switch) for t in np.arange(0.5, 3.0, 0.25)
              for switch in ({0: float(t)}, {1: float(t)}, {0: float(t), 1: float(t) + 0.3})]
    worst = min(margin(after, start, 0.4)
                for after in flown_after_stop(flight, sc, SIMULATOR_HOLD, events, False))
    if modelled:
        assert worst >= -TOL
    else:
        assert worst < -TOL  # measured: 3.3 cm closer than delta
