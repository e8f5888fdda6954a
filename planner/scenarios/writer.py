"""Scenario documents to TOML text, in the layout of the shipped files (config/scenarios/).

Only what a scenario holds is written: strings, numbers and booleans at the top and in the
settings tables, and one [[drones]] table per drone with its start, goal and waypoints. Python
reads TOML (tomllib) but does not write it; this small writer spares a dependency.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

from planner.scenarios.scenario import TOP_KEYS


def scenario_toml(document: Mapping[str, Any], comment: str = "") -> str:
    """The TOML text of a scenario `document` (the mapping `parse_scenario` reads), headed by
    `comment` (one "# " line per line of it).

    Raises:
        TypeError: A value is not a string, number, boolean or list of numbers.
    """
    lines = [f"# {line}".rstrip() for line in comment.splitlines()]
    tables = {k: v for k, v in document.items() if isinstance(v, Mapping)}
    for key in dict.fromkeys(("name", "description", "duration") + TOP_KEYS):  # the head first
        if key in document and key not in tables and key != "drones":
            lines.append(f"{key} = {_value(document[key])}")
    for key, table in tables.items():
        lines += ["", f"[{key}]"] + [f"{k} = {_value(v)}" for k, v in table.items()]
    for drone in document.get("drones", ()):
        lines += ["", "[[drones]]"] + [f"{k} = {_value(v)}" for k, v in drone.items()]
    return "\n".join(lines) + "\n"


def _value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise TypeError(f"{value!r} has no place in a scenario file; use a finite number")
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string is a JSON string
    if isinstance(value, Sequence):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} {value!r} to a scenario file")
