"""The settings tables of a scenario ([planner], [graph], [network]) into planner.config types.

Each key maps 1:1 onto a field of `PlannerConfig`, `GraphConfig` or `NetworkConfig`; the key
lists below are taken from those dataclasses, so a new field is a new key.
"""

from __future__ import annotations

import typing
from collections.abc import Mapping
from dataclasses import fields
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.config import GraphConfig, NetworkConfig, PlannerConfig
from planner.exceptions import ConfigurationError
from planner.scenarios.toml_tables import TableParser

PLANNER_KEYS = tuple(f.name for f in fields(PlannerConfig) if f.name != "world")
"""The [planner] keys: every PlannerConfig field but `world` (the [world] table's)."""
GRAPH_KEYS = tuple(f.name for f in fields(GraphConfig))
GRAPH_KINDS = typing.get_args(typing.get_type_hints(GraphConfig)["kind"])
NETWORK_KEYS = tuple(f.name for f in fields(NetworkConfig))

_PLANNER_TYPES = typing.get_type_hints(PlannerConfig)


class SettingsTables(TableParser):
    """Validators of the [planner], [graph] and [network] tables of one document."""

    def planner(self, table: Mapping[str, Any]) -> PlannerConfig:
        self.check_keys(table, PLANNER_KEYS, "planner.")
        values: dict[str, Any] = {}
        for key, value in table.items():
            kind = _PLANNER_TYPES[key]
            full = "planner." + key
            if kind is int:
                values[key] = self.integer(value, full)
            elif kind is float:
                values[key] = self.number(value, full)
            elif typing.get_origin(kind) is typing.Literal:
                values[key] = self.choice(value, full, typing.get_args(kind))
            else:  # pragma: no cover - a PlannerConfig field of a type this parser lacks
                raise TypeError(f"PlannerConfig.{key} has unsupported type {kind!r}")
        try:
            return PlannerConfig(**values)
        except ConfigurationError as e:
            raise self.error("planner", f"settings that work together ({e})") from e

    def graph(self, table: Mapping[str, Any], size: int) -> GraphConfig:
        self.check_keys(table, GRAPH_KEYS, "graph.")
        kind = self.choice(table.get("kind", "complete"), "graph.kind", GRAPH_KINDS)
        update_every = self.integer(table.get("update_every", 1), "graph.update_every")
        if update_every < 1:
            raise self.error(
                "graph.update_every", "an integer >= 1 (replans per graph)", update_every
            )
        comm_range = self.number(
            table.get("range", GraphConfig.range), "graph.range", positive=True
        )
        max_neighbours = self.integer(table.get("max_neighbours", 0), "graph.max_neighbours")
        if max_neighbours < 0:
            raise self.error(
                "graph.max_neighbours", "an integer >= 0 (neighbours per drone; 0: no cap)",
                max_neighbours,
            )
        sequence: tuple[npt.NDArray[np.bool_], ...] = ()
        if "sequence" in table:
            sequence = self.sequence(table["sequence"], size)
        elif kind == "sequence":
            raise self.error(
                "graph.sequence", f'a list of {size}x{size} 0/1 matrices (kind = "sequence")'
            )
        return GraphConfig(
            kind=kind,  # type: ignore[arg-type]  # checked against GRAPH_KINDS above
            sequence=sequence,
            update_every=update_every,
            range=comm_range,
            max_neighbours=max_neighbours,
        )

    def network(self, table: Mapping[str, Any]) -> NetworkConfig:
        self.check_keys(table, NETWORK_KEYS, "network.")
        loss = self.bounded(table.get("loss", NetworkConfig.loss), "network.loss", 0.0, 1.0)
        seed = self.integer(table.get("seed", NetworkConfig.seed), "network.seed")
        return NetworkConfig(loss=loss, seed=seed)

    def sequence(self, value: Any, size: int) -> tuple[npt.NDArray[np.bool_], ...]:
        key = "graph.sequence"
        shape = f"{size}x{size}"
        if not isinstance(value, list) or not value:
            raise self.error(key, f"a non-empty list of {shape} 0/1 matrices", value)
        matrices = []
        for g, matrix in enumerate(value):
            mkey = f"{key}[{g}]"
            rows_ok = isinstance(matrix, list) and len(matrix) == size
            if not rows_ok or not all(isinstance(r, list) and len(r) == size for r in matrix):
                raise self.error(
                    mkey, f"a {shape} matrix (one row and column per drone, {size} drones)", matrix
                )
            adjacency = np.zeros((size, size), dtype=bool)
            for i, row in enumerate(matrix):
                for j, entry in enumerate(row):
                    if isinstance(entry, bool) or entry not in (0, 1):
                        raise self.error(f"{mkey}[{i}][{j}]", "0 or 1", entry)
                    adjacency[i, j] = entry == 1
            for i in range(size):
                if adjacency[i, i]:
                    raise self.error(f"{mkey}[{i}][{i}]", "0 on the diagonal (no self-links)", 1)
            asymmetric = np.argwhere(adjacency != adjacency.T)
            if asymmetric.size:
                i, j = (int(x) for x in asymmetric[0])
                raise self.error(
                    mkey,
                    f"a symmetric matrix ([{i}][{j}] = {int(adjacency[i, j])} but "
                    f"[{j}][{i}] = {int(adjacency[j, i])})",
                )
            matrices.append(adjacency)
        return tuple(matrices)
