"""Communication graphs and their components."""

from __future__ import annotations

import numpy as np
import pytest

from planner.config import GraphConfig
from planner.exceptions import ConfigurationError
from planner.graph import adjacency, component_of, diameter, topology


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
