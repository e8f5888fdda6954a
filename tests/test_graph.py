"""Communication graphs and their components."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.config import GraphConfig
from planner.exceptions import ConfigurationError
from planner.graph import adjacency, component_of, diameter, nearest_neighbours, topology


def test_complete_and_none() -> None:
    pos = np.zeros((4, 3))
    assert adjacency(GraphConfig("complete"), 0, pos).sum() == 12
    assert adjacency(GraphConfig("none"), 0, pos).sum() == 0


def test_sequence_is_cycled_every_update_every_replans() -> None:
    g1 = np.array([[0, 1, 0, 0], [1, 0, 0, 0], [0, 0, 0, 1], [0, 0, 1, 0]], bool)
    g2 = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [1, 0, 0, 0], [0, 1, 0, 0]], bool)
    graph = GraphConfig("sequence", (g1, g2), update_every=2)
    pos = np.zeros((4, 3))
    picks = [adjacency(graph, r, pos) for r in range(5)]
    for r, expected in enumerate([g1, g1, g2, g2, g1]):
        np.testing.assert_array_equal(picks[r], expected)


def test_range_graph_links_drones_within_range() -> None:
    pos = np.array([[0, 0, 0], [2.9, 0, 0], [6.0, 0, 0]], float)
    adj = adjacency(GraphConfig("range", range=3.0), 0, pos)
    assert adj[0, 1] and not adj[0, 2] and not adj[1, 2]
    assert component_of(adj, 0) == [0, 1]


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 30), st.integers(1, 8), st.integers(0, 2**31), st.floats(0.5, 6.0))
def test_the_neighbour_cap_keeps_the_mutually_nearest_links(
    m: int, k: int, seed: int, comm_range: float
) -> None:
    """A capped graph: symmetric, within the graph it caps, at most k links a drone, and a
    link kept exactly when each end is among the other's k nearest (ties to the lower
    index), checked against a sort of each drone's neighbours by (distance, index)."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform(0.0, 5.0, size=(m, 3))
    pos[rng.random(m) < 0.2] = pos[0]  # some drones at one point: ties
    base = adjacency(GraphConfig("range", range=comm_range), 0, pos)
    dist = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.testing.assert_array_equal(base, (dist <= comm_range) & ~np.eye(m, dtype=bool))
    capped = adjacency(GraphConfig("range", range=comm_range, max_neighbours=k), 0, pos)
    np.testing.assert_array_equal(capped, nearest_neighbours(base, pos, k))
    assert np.array_equal(capped, capped.T) and not (capped & ~base).any()
    assert capped.sum(axis=1).max(initial=0) <= k
    nearest = [set(sorted(np.flatnonzero(base[i]), key=lambda j: (dist[i, j], j))[:k])
               for i in range(m)]
    for i in range(m):
        for j in range(m):
            assert capped[i, j] == (j in nearest[i] and i in nearest[j])


def test_a_complete_graph_capped_links_the_nearest() -> None:
    pos = np.array([[0, 0, 0], [1, 0, 0], [3, 0, 0], [3.5, 0, 0]], float)
    adj = adjacency(GraphConfig("complete", max_neighbours=1), 0, pos)
    assert {(int(i), int(j)) for i, j in np.argwhere(adj) if i < j} == {(0, 1), (2, 3)}


def test_a_lost_vehicle_takes_no_place_among_the_nearest() -> None:
    pos = np.array([[0, 0, 0], [0.5, 0, 0], [1.2, 0, 0]], float)
    graph = GraphConfig("complete", max_neighbours=1)
    assert adjacency(graph, 0, pos)[0, 1]
    adj = adjacency(graph, 0, pos, active=[True, False, True])
    assert adj[0, 2] and not adj[:, 1].any() and not adj[1].any()


def test_wrong_matrix_size_is_a_clear_error() -> None:
    graph = GraphConfig("sequence", (np.zeros((3, 3), bool),))
    with pytest.raises(ConfigurationError, match=r"shape \(3, 3\), expected \(4, 4\)"):
        adjacency(graph, 0, np.zeros((4, 3)))


def test_diameter_of_a_path() -> None:
    adj = np.zeros((4, 4), bool)
    for i in range(3):
        adj[i, i + 1] = adj[i + 1, i] = True
    assert diameter(adj, [0, 1, 2, 3]) == 3
    assert diameter(~np.eye(4, dtype=bool), [0, 1, 2, 3]) == 1


def test_topology_gives_every_agent_its_component_and_diameter() -> None:
    rng = np.random.default_rng(3)
    for _ in range(20):
        m = int(rng.integers(1, 9))
        adj = rng.random((m, m)) < 0.3
        adj = (adj | adj.T) & ~np.eye(m, dtype=bool)
        active = rng.random(m) < 0.8
        components, diameters = topology(adj, active)
        keep = adj & active[None, :] & active[:, None]
        for i in range(m):
            members = component_of(adj, i, active)
            assert [j for j in range(m) if components[j] == components[i]] == members
            assert components[i] == members[0]
            assert diameters[i] == diameter(keep, members)
