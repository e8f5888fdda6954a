"""The checks of a scenario that span keys, which no field's type can say: the graph's
adjacency matrices (their size is the number of drones) and the separation warnings."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

Error = Callable[..., Exception]
"""error(key, expected, got=None): the exception to raise, naming the file."""


def adjacency_sequence(
    document: Mapping[str, Any], size: int, error: Error
) -> tuple[npt.NDArray[np.bool_], ...]:
    """The document's `graph.sequence` (none: ()), as symmetric 0/1 matrices, `size` x `size`
    each, with no self-links."""
    table = document.get("graph")
    if not isinstance(table, Mapping) or "sequence" not in table:
        return ()
    key, value = "graph.sequence", table["sequence"]
    shape = f"{size}x{size}"
    if not isinstance(value, list) or not value:
        raise error(key, f"a non-empty list of {shape} 0/1 matrices", value)
    matrices = []
    for g, matrix in enumerate(value):
        mkey = f"{key}[{g}]"
        rows_ok = isinstance(matrix, list) and len(matrix) == size
        if not rows_ok or not all(isinstance(r, list) and len(r) == size for r in matrix):
            raise error(
                mkey, f"a {shape} matrix (one row and column per drone, {size} drones)", matrix
            )
        adjacency = np.zeros((size, size), dtype=bool)
        for i, row in enumerate(matrix):
            for j, entry in enumerate(row):
                if isinstance(entry, bool) or entry not in (0, 1):
                    raise error(f"{mkey}[{i}][{j}]", "0 or 1", entry)
                adjacency[i, j] = entry == 1
        for i in range(size):
            if adjacency[i, i]:
                raise error(f"{mkey}[{i}][{i}]", "0 on the diagonal (no self-links)", 1)
        asymmetric = np.argwhere(adjacency != adjacency.T)
        if asymmetric.size:
            i, j = (int(x) for x in asymmetric[0])
            raise error(
                mkey,
                f"a symmetric matrix ([{i}][{j}] = {int(adjacency[i, j])} but "
                f"[{j}][{i}] = {int(adjacency[j, i])})",
            )
        matrices.append(adjacency)
    return tuple(matrices)


def separation_warnings(
    starts: Sequence[npt.NDArray[np.float64]],
    goals: Sequence[npt.NDArray[np.float64]],
    min_separation: float,
    source: str,
) -> tuple[str, ...]:
    """One line per pair of drones that start, or whose goals lie, closer than
    `min_separation` [m]."""
    warnings = []
    for what, points in (("start", starts), ("goal", goals)):
        for i, j in itertools.combinations(range(len(points)), 2):
            distance = float(np.linalg.norm(points[i] - points[j]))
            if distance < min_separation:
                subject = (
                    f"drones {i} and {j} start"
                    if what == "start"
                    else f"the goals of drones {i} and {j} lie"
                )
                warnings.append(
                    f"{source}: {subject} {distance:.3f} m apart, closer than "
                    f"planner.min_separation = {min_separation:g} m"
                )
    return tuple(warnings)
