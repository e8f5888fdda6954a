"""The continuous-time separation bound is a true lower bound, and tight."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.admm.model import DoubleIntegrator
from planner.safety.continuous import clearance, clearance_floor, segment_distance

vec = st.lists(st.floats(-2, 2, allow_nan=False), min_size=3, max_size=3)


@settings(max_examples=200, deadline=None)
@given(dp=vec, dv=vec, da=vec)
def test_clearance_bounds_the_true_minimum(dp, dv, da) -> None:
    dp, dv, da = (np.array(x)[None] for x in (dp, dv, da))
    dt = 0.1
    bound = clearance(dp, dv, da, dt)[0]
    s = np.linspace(0, dt, 2001)[:, None]
    true_min = np.linalg.norm(dp + dv * s + 0.5 * da * s * s, axis=1).min()
    assert bound <= true_min + 1e-12
    # Tight: the arc is within one sag of each chord, so the bound loses at most two sags
    # (plus the resolution of the sampled "true" minimum).
    sag = np.linalg.norm(da) * (dt / 4) ** 2 / 8
    assert true_min - bound <= 2 * sag + 1e-4


@settings(max_examples=200, deadline=None)
@given(dp=vec, dv=vec, da=vec)
def test_the_pruning_bound_is_a_lower_bound_too(dp, dv, da) -> None:
    dp, dv, da = (np.array(x)[None] for x in (dp, dv, da))
    dt = 0.1
    s = np.linspace(0, dt, 2001)[:, None]
    true_min = np.linalg.norm(dp + dv * s + 0.5 * da * s * s, axis=1).min()
    assert clearance_floor(dp, dv, da, dt)[0] <= true_min + 1e-12


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), spread=st.floats(0.2, 6.0))
def test_the_certificate_s_pruned_margins_decide_as_the_exact_ones(seed, spread) -> None:
    """The certificate's margins of many pairs (far ones pruned) bound the sampled distance
    less the floor from below, equal the exact margins below PRUNE, and decide as they do."""
    from planner.safety.certificate import PRUNE, _many
    from planner.safety.continuous import clearance_margin

    rng = np.random.default_rng(seed)
    model = DoubleIntegrator(0.1, exact=True)

    def motions(count):
        u = rng.uniform(-1, 1, (count, 12, 3))
        pv = [model.simulate(rng.uniform(-spread, spread, 3), rng.normal(size=3), u[k])
              for k in range(count)]
        return np.stack([p for p, _ in pv]), np.stack([v for _, v in pv]), u

    x, y = motions(2), motions(9)
    floor = rng.uniform(0.0, 0.6, (9, 12))
    got = _many(x, y, floor, 0.1)
    dp, dv, da = (a[:, None] - b[None] for a, b in zip(x, y))
    exact = clearance_margin(dp[..., :-1, :], dv[..., :-1, :], da, 0.1,
                             np.broadcast_to(floor, (2, 9, 12))).min(axis=-1)
    pruned = got >= PRUNE
    assert (got[~pruned] == exact[~pruned]).all()
    assert (exact[pruned] >= 0).all()
    s = np.linspace(0, 0.1, 41)[:, None]
    pts = (dp[..., :-1, None, :] + dv[..., :-1, None, :] * s
           + 0.5 * da[..., None, :] * (s * s))  # (2, 9, 12, 41, 3)
    sampled = (np.linalg.norm(pts, axis=-1).min(axis=-1) - floor).min(axis=-1)
    assert (got <= sampled + 1e-9).all()


def test_passing_between_samples_is_caught() -> None:
    # Samples 0.5 m either side of the other drone, but the path goes straight through it.
    dp = np.array([[-0.5, 0.0, 0.0]])
    dv = np.array([[10.0, 0.0, 0.0]])
    assert clearance(dp, dv, np.zeros((1, 3)), 0.1)[0] < 1e-9
    assert segment_distance(np.array([-0.5, 0, 0]), np.array([0.5, 0, 0])) == 0.0



def test_the_fleet_s_planned_separation_is_the_smallest_pairwise_clearance() -> None:
    from planner.agents.fleet import min_plan_separation
    from planner.protocol.plan import Plan
    from planner.safety.continuous import plan_clearance

    rng = np.random.default_rng(7)
    plans = []
    for i in range(7):
        u = rng.uniform(-1, 1, size=(10, 3))
        p, v = DoubleIntegrator(0.1, exact=True).simulate(rng.normal(size=3), np.zeros(3), u)
        plans.append(Plan(i, 0, 0.0, 0.1, p, v, u))
    loop = min(
        float(plan_clearance(a.positions, a.velocities, a.accelerations,
                             b.positions, b.velocities, b.accelerations, 0.1).min())
        for k, a in enumerate(plans) for b in plans[k + 1:]
    )
    assert min_plan_separation(plans, chunk=4) == loop
    assert min_plan_separation(plans[:1]) == float("inf")


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), spread=st.floats(0.0, 3.0), i=st.integers(0, 5),
       j=st.integers(0, 5))
def test_both_drones_of_a_pair_get_the_same_floors_and_planes(seed, spread, i, j) -> None:
    """The separating-plane rule needs both drones of a pair to compute exactly the same
    floors and mid-motion, and normals of opposite orientation, each in its own order
    (spread 0 starts both at one point: the degenerate normal)."""
    from planner.safety.commitment import Motion, pairs, stack_motions

    if i == j:
        j = (i + 1) % 6
    rng = np.random.default_rng(seed)
    model = DoubleIntegrator(0.1, exact=True)
    start = rng.uniform(-1, 1, 3)
    motion = []
    for _ in range(2):
        u = rng.uniform(-1, 1, (12, 3)) * (spread > 0)
        p, v = model.simulate(start + rng.uniform(-spread, spread, 3), 0.3 * rng.normal(size=3)
                              * (spread > 0), u)
        motion.append(Motion(p, v, u))
    mine = pairs(i, motion[0], [j], stack_motions([motion[1]]), 0.4, 0.1)
    theirs = pairs(j, motion[1], [i], stack_motions([motion[0]]), 0.4, 0.1)
    assert (mine.floor == theirs.floor).all()
    assert (mine.normal == -theirs.normal).all()
    assert (mine.mid.positions == theirs.mid.positions).all()
    assert (mine.mid.accelerations == theirs.mid.accelerations).all()
    assert np.allclose(np.linalg.norm(mine.normal, axis=-1), 1.0)
