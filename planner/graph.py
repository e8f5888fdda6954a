"""Communication graphs: complete, none, a cycled sequence (the seed's time-varying topologies)
and range-based (the seed's future work 7.2), plus the connected components the agents need."""

from __future__ import annotations

from collections import deque

import numpy as np
import numpy.typing as npt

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
    seen = {node}
    queue = deque([node])
    while queue:
        u = queue.popleft()
        for v in np.flatnonzero(adj[u] & ok):
            if int(v) not in seen:
                seen.add(int(v))
                queue.append(int(v))
    return sorted(seen)


def diameter(adj: BoolArray, nodes: list[int]) -> int:
    """Largest hop distance between two nodes of a connected node set."""
    best = 0
    index = set(nodes)
    for s in nodes:
        dist = {s: 0}
        queue = deque([s])
        while queue:
            u = queue.popleft()
            for nxt in np.flatnonzero(adj[u]):
                v = int(nxt)
                if v in index and v not in dist:
                    dist[v] = dist[u] + 1
                    queue.append(v)
        best = max(best, max(dist.values()))
    return best
