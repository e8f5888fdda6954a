"""Communication graphs: complete, none, a cycled sequence (the seed's time-varying topologies)
and range-based (the seed's future work 7.2), plus the connected components the agents need."""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components, shortest_path

from planner.config import GraphConfig
from planner.exceptions import ConfigurationError

BoolArray = npt.NDArray[np.bool_]


def adjacency(graph: GraphConfig, replan_index: int, positions: npt.ArrayLike) -> BoolArray:
    """The graph in force at replan number `replan_index` (0-based).

    Args:
        graph: The scenario's graph settings.
        replan_index: Which replan this is; a sequence advances every `update_every` replans
            and is cycled.
        positions: Current positions (M, 3) [m], used by kind "range".

    Returns:
        (M, M) symmetric boolean adjacency with a False diagonal.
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
        dist = np.linalg.norm(pos[:, None, :] - pos[None, :, :], axis=-1)
        adj = dist <= graph.range
    else:
        raise ConfigurationError(f"unknown graph kind {graph.kind!r}")
    adj = adj | adj.T
    np.fill_diagonal(adj, False)
    return adj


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
