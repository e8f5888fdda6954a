"""Communication graphs: complete, none, a cycled sequence (the seed's time-varying topologies)
and range-based (the seed's future work 7.2), optionally capped to each drone's nearest
neighbours, plus the connected components the agents need (`topology` for the whole graph,
`neighbourhood` for one drone)."""

from __future__ import annotations

import functools
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, shortest_path
from scipy.spatial import cKDTree

from planner.config import GraphConfig
from planner.exceptions import ConfigurationError

BoolArray = npt.NDArray[np.bool_]


def adjacency(
    graph: GraphConfig, replan_index: int, positions: npt.ArrayLike,
    active: npt.ArrayLike | None = None,
) -> BoolArray:
    """The graph in force at replan number `replan_index` (0-based).

    Args:
        graph: The scenario's graph settings.
        replan_index: Which replan this is; a sequence advances every `update_every` replans
            and is cycled.
        positions: Current positions (M, 3) [m], used by kind "range" and by the
            neighbour cap.
        active: Which drones are still flown, (M,) bool (default: all); the others have no
            links, so a lost vehicle takes no drone's place among its nearest.

    Returns:
        (M, M) symmetric boolean adjacency with a False diagonal, every row with at most
        `graph.max_neighbours` True entries when that is set.
    """
    pos = np.asarray(positions, dtype=float)
    m = pos.shape[0]
    if graph.kind == "complete":
        adj = ~np.eye(m, dtype=bool)
    elif graph.kind == "none":
        adj = np.zeros((m, m), dtype=bool)
    elif graph.kind == "sequence":
        if not graph.sequence:
            raise ConfigurationError("graph kind 'sequence' needs at least one matrix")
        index = (replan_index // max(graph.update_every, 1)) % len(graph.sequence)
        adj = np.array(graph.sequence[index], dtype=bool)
        if adj.shape != (m, m):
            raise ConfigurationError(
                f"graph matrix {index} has shape {adj.shape}, expected ({m}, {m}) for {m} drones"
            )
    elif graph.kind == "range":
        pairs = cKDTree(pos).query_pairs(graph.range, output_type="ndarray")
        adj = np.zeros((m, m), dtype=bool)
        adj[pairs[:, 0], pairs[:, 1]] = True
    else:
        raise ConfigurationError(f"unknown graph kind {graph.kind!r}")
    adj = adj | adj.T
    np.fill_diagonal(adj, False)
    if active is not None:
        ok = np.asarray(active, dtype=bool)
        adj &= ok[None, :] & ok[:, None]
    if graph.max_neighbours > 0:
        adj = nearest_neighbours(adj, pos, graph.max_neighbours)
    return adj


def nearest_neighbours(adj: BoolArray, positions: npt.ArrayLike, k: int) -> BoolArray:
    """The links of `adj` between drones that are each among the other's `k` nearest
    neighbours in `adj` (ties to the lower index): symmetric, at most `k` per drone.

    Args:
        adj: (M, M) symmetric boolean adjacency with a False diagonal.
        positions: (M, 3) [m] where the drones are.
        k: Neighbours each drone may keep (>= 1).
    """
    pos = np.asarray(positions, dtype=float)
    dist = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
    dist[~adj] = np.inf
    order = np.argsort(dist, axis=1, kind="stable")[:, :k]
    rows = np.repeat(np.arange(adj.shape[0]), order.shape[1])
    chosen = np.zeros_like(adj)
    chosen[rows, order.ravel()] = True
    return chosen & chosen.T & adj


def component_of(adj: BoolArray, node: int, active: BoolArray | None = None) -> list[int]:
    """Sorted nodes of the connected component of `node` among the active nodes."""
    ok = np.ones(adj.shape[0], bool) if active is None else np.asarray(active, bool)
    keep = np.asarray(adj, bool) & ok[None, :] & ok[:, None]
    labels = _labels(keep.tobytes(), keep.shape[0])
    members = np.flatnonzero(labels == labels[node])
    return sorted(int(j) for j in members if ok[j] or j == node)


@functools.lru_cache(maxsize=8)
def _labels(adj_bytes: bytes, m: int) -> npt.NDArray[np.int32]:
    # Every agent of a round asks about the same graph: label its components once.
    adj = np.frombuffer(adj_bytes, dtype=bool).reshape(m, m)
    _, labels = connected_components(csr_matrix(adj), directed=False)
    return np.asarray(labels, dtype=np.int32)


def diameter(adj: BoolArray, nodes: list[int]) -> int:
    """Largest hop distance between two nodes of a connected node set."""
    if len(nodes) < 2:
        return 0
    sub = np.asarray(adj, bool)[np.ix_(nodes, nodes)]
    hops = shortest_path(csr_matrix(sub), unweighted=True, directed=False)
    return int(hops[np.isfinite(hops)].max())


def neighbourhood(
    adj: npt.ArrayLike, node: int, active: npt.ArrayLike | None = None,
    components: Sequence[int] | None = None, diameters: Sequence[int] | None = None,
) -> tuple[list[int], list[int], int]:
    """The neighbours of `node` among the active nodes, its component's sorted nodes and that
    component's hop diameter: from `components` and `diameters` when given (`topology`,
    computed once for the whole graph: only the node's own row of `adj` is read then), else
    computed here."""
    graph = np.asarray(adj, bool)
    ok = np.ones(graph.shape[0], bool) if active is None else np.asarray(active)
    keep = graph & ok[None, :] & ok[:, None]
    neighbours = [int(j) for j in np.flatnonzero(keep[node])]
    if components is not None and diameters is not None:
        label = components[node]
        return neighbours, [j for j, c in enumerate(components) if c == label], diameters[node]
    component = component_of(keep, node, ok)
    return neighbours, component, _diameter(keep.tobytes(), keep.shape[0], tuple(component))


@functools.lru_cache(maxsize=256)
def _diameter(adj_bytes: bytes, m: int, component: tuple[int, ...]) -> int:
    # Every agent of a component asks about the same one: measure it once.
    adj = np.frombuffer(adj_bytes, dtype=bool).reshape(m, m)
    return diameter(adj, list(component))


def topology(
    adj: BoolArray, active: BoolArray | None = None
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Each node's component label (the smallest index of its component among the active
    nodes; an inactive node is alone) and that component's hop diameter, computed once for
    the whole graph (`ReplanRequest.components`, `.diameters`)."""
    m = adj.shape[0]
    ok = np.ones(m, bool) if active is None else np.asarray(active, bool)
    keep = np.asarray(adj, bool) & ok[None, :] & ok[:, None]
    _, labels = connected_components(csr_matrix(keep), directed=False)
    first: dict[int, int] = {}
    for j in range(m):
        first.setdefault(int(labels[j]), j)
    members: dict[int, list[int]] = {}
    for j in range(m):
        members.setdefault(first[int(labels[j])], []).append(j)
    sizes = {c: diameter(keep, nodes) for c, nodes in members.items()}
    components = tuple(first[int(labels[j])] for j in range(m))
    return components, tuple(sizes[c] for c in components)
