"""The continuous-time separation bound is a true lower bound, and tight."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.model import DoubleIntegrator
from planner.safety import clearance, segment_distance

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


def test_passing_between_samples_is_caught() -> None:
    # Samples 0.5 m either side of the other drone, but the path goes straight through it.
    dp = np.array([[-0.5, 0.0, 0.0]])
    dv = np.array([[10.0, 0.0, 0.0]])
    assert clearance(dp, dv, np.zeros((1, 3)), 0.1)[0] < 1e-9
    assert segment_distance(np.array([-0.5, 0, 0]), np.array([0.5, 0, 0])) == 0.0



def test_the_fleet_s_planned_separation_is_the_smallest_pairwise_clearance() -> None:
    from planner.fleet import min_plan_separation
    from planner.plan import Plan
    from planner.safety import plan_clearance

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
