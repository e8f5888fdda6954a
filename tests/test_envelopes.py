"""Pairs of failsafe envelopes (planner/safety/envelopes.py): the margins of windowed capsules are
lower bounds, exact where they decide, and the same floats for both drones of a pair."""

from __future__ import annotations

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.safety.envelopes import (
    FOREVER,
    PRUNE,
    Pieces,
    margins,
    plane_margins,
    segment_segment_distance,
)


def pieces(rng: np.random.Generator, count: int, size: int, steps: int,
           spread: float) -> Pieces:
    start = rng.uniform(-spread, spread, (count, size, 3))
    end = start + rng.normal(size=(count, size, 3)) * rng.uniform(0, 0.8, (count, size, 1))
    radius = rng.uniform(0.0, 0.3, (count, size))
    radius[rng.random((count, size)) < 0.1] = -np.inf  # pieces that hold nothing
    first = rng.integers(0, steps + 3, (count, size))
    last = np.where(rng.random((count, size)) < 0.3, FOREVER,
                    first + rng.integers(0, 8, (count, size)))
    return Pieces(start, end, radius, first, last)


def brute(x: Pieces, y: Pieces, floor: np.ndarray, steps: int) -> np.ndarray:
    V, K = x.radius.shape
    J, M = y.radius.shape
    out = np.full((V, J), np.inf)
    end = steps - 1
    for v, j, k, m in itertools.product(range(V), range(J), range(K), range(M)):
        f1, l1 = min(x.first[v, k], end), min(x.last[v, k], end)
        f2, l2 = min(y.first[j, m], end), min(y.last[j, m], end)
        if f1 <= l2 and f2 <= l1:
            d = segment_segment_distance(x.start[v, k], x.end[v, k], y.start[j, m],
                                         y.end[j, m])
            out[v, j] = min(out[v, j], d - x.radius[v, k] - y.radius[j, m] - floor[v, j])
    return out


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.3, 4.0), st.integers(5, 20))
def test_margins_bound_every_piece_pair_and_are_exact_where_they_decide(seed, spread,
                                                                        steps) -> None:
    rng = np.random.default_rng(seed)
    x = pieces(rng, 2, int(rng.integers(1, 20)), steps, spread)
    y = pieces(rng, 3, int(rng.integers(1, 20)), steps, spread)
    floor = rng.uniform(0.0, 0.5, (2, 3))
    got = margins(x, y, floor, np.array([False, True, False]), steps)
    want = brute(x, y, floor, steps)
    assert (got <= want + 1e-9).all()
    near = want < PRUNE
    np.testing.assert_allclose(got[near], want[near], atol=1e-9)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.floats(0.3, 3.0))
def test_both_drones_of_a_pair_get_the_same_floats(seed, spread) -> None:
    """Drone i (index 2) against drones 0 and 5, and each of them against drone i: the
    lower index goes first, so every margin is bit for bit the same."""
    rng = np.random.default_rng(seed)
    steps = 12
    mine = pieces(rng, 1, 14, steps, spread)
    others = pieces(rng, 2, 14, steps, spread)  # drones 0 and 5
    floor = np.array([[0.4, 0.35]])
    ours = margins(mine, others, floor, np.array([True, False]), steps)
    for q, swap in enumerate([False, True]):  # drone 0 sees i above it, drone 5 below
        theirs = margins(others.rows(np.array([q])), mine, floor[:, q:q + 1],
                         np.array([swap]), steps)
        assert theirs[0, 0] == ours[0, q]


def test_plane_margins_bound_the_pieces_over_their_windows() -> None:
    rng = np.random.default_rng(3)
    steps = 10
    x = pieces(rng, 2, 9, steps, 2.0)
    normal = rng.normal(size=(3, steps, 3))
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    offset = rng.uniform(-1, 1, (3, steps))
    floor = np.array([0.4, 0.3, 0.2])
    got = plane_margins(x, normal, offset, floor)
    s = np.linspace(0.0, 1.0, 51)
    for v, j in itertools.product(range(2), range(3)):
        worst = np.inf
        for k in range(9):
            if not np.isfinite(x.radius[v, k]):
                continue
            pts = x.start[v, k] + s[:, None] * (x.end[v, k] - x.start[v, k])
            for n in range(min(x.first[v, k], steps - 1), min(x.last[v, k], steps - 1) + 1):
                g = (pts @ normal[j, n]).min() + offset[j, n] - x.radius[v, k] - floor[j] / 2
                worst = min(worst, g)
        assert got[v, j] <= worst + 1e-9
        assert got[v, j] >= worst - 1e-9  # exact: a capsule's least is at an end
