"""The stopping rule alone: without lost messages, every agent of a connected graph stops at
the iteration a central observer of all residuals would pick."""

from __future__ import annotations

import numpy as np
from hypothesis import event, given, settings
from hypothesis import strategies as st

from planner.admm.stopping import StoppingRule
from planner.graph import diameter

TOL = 1e-3


@st.composite
def connected_graphs(draw: st.DrawFn) -> np.ndarray:
    m = draw(st.integers(1, 9))
    adj = np.zeros((m, m), bool)
    for j in range(1, m):  # a random tree keeps it connected, then a few more links
        i = draw(st.integers(0, j - 1))
        adj[i, j] = adj[j, i] = True
    for _ in range(draw(st.integers(0, m))):
        i, j = draw(st.integers(0, m - 1)), draw(st.integers(0, m - 1))
        if i != j:
            adj[i, j] = adj[j, i] = True
    return adj


@st.composite
def convergence(draw: st.DrawFn, m: int, cap: int) -> list[list[bool]]:
    """Each agent's residual below the tolerance (True) or not, per iteration: an agent
    converges from an iteration of its own on (around a common one, so that the component
    can stop before the cap), or never, and may dip below the tolerance a few times before
    (a residual is not monotone)."""
    base = draw(st.integers(0, cap))
    out = []
    for _ in range(m):
        late = draw(st.integers(-1, 6))  # -1: never converges this round
        dips = draw(st.sets(st.integers(0, cap - 1), max_size=3))
        start = None if late < 0 else base + late
        out.append([(start is not None and t >= start) or t in dips for t in range(cap)])
    return out


@settings(max_examples=60, deadline=None)
@given(connected_graphs(), st.data())
def test_every_agent_stops_where_a_central_rule_would(adj: np.ndarray, data: st.DataObject) -> None:
    m = adj.shape[0]
    nodes = list(range(m))
    d = diameter(adj, nodes)
    cap = 25
    below = data.draw(convergence(m, cap))
    expected = next((t for t in range(cap) if t + 1 >= cap
                     or (t >= d and all(below[i][t - d] for i in nodes))), cap - 1)
    event("stops before the cap" if expected < cap - 1 else "stops at the cap")
    rules = [StoppingRule(i, nodes, d, TOL) for i in nodes]
    stopped: dict[int, int] = {}
    for t in range(cap):
        # The Trajectory of iteration t carries what each agent knew after iteration t - 1.
        sent = {i: rules[i].table(t) for i in nodes}
        for i in nodes:
            for j in np.flatnonzero(adj[i]):
                rules[i].learn(sent[int(j)])
            rules[i].record(t, 0.0 if below[i][t] else 1.0)
        for i in nodes:
            if i not in stopped and rules[i].stop_after(t, cap):
                stopped[i] = t
        if len(stopped) == m:
            break
    assert stopped == {i: expected for i in nodes}


def test_masks_carry_only_the_window_and_only_the_converged() -> None:
    rule = StoppingRule(2, [0, 1, 2], diameter=2, tolerance=TOL)
    rule.record(0, 0.5)  # not converged: no bit
    rule.record(1, 1e-4)
    rule.learn(((1, 0b001), (2, 0b011)))
    rule.record(2, 1e-4)
    assert rule.table(3) == ((1, 0b101), (2, 0b111))
    assert rule.table(4) == ((2, 0b111),)  # iteration 1 is past the diameter
    assert not rule.stop_after(3, 30)  # iteration 1: drone 1 not known to have converged
    assert rule.stop_after(4, 30)
    assert rule.stop_after(29, 30)  # the cap
