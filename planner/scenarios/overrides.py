"""The `--set KEY=VALUE` grammar: dotted keys into a TOML document, checked against its schema.

A key is dotted and may index an array of tables: `planner.horizon`, `graph.kind`,
`drones[1].goal`. A value is read as a TOML value ("10", "0.5", "[1, 2, 3]", "true", '"x"')
and, when it is not one, taken as a bare string (so `graph.kind=none` works). Only the key is
checked here, against an `OverrideSchema`; the value is validated later with the rest of the
document, and an error in it is blamed on the override (`blame_override`).
"""

from __future__ import annotations

import copy
import logging
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from planner.exceptions import ScenarioError
from planner.scenarios.toml_tables import known_key_expected

logger = logging.getLogger(__name__)

OVERRIDE_SOURCE = "<override>"
"""The `path` of a ScenarioError caused by a malformed or unknown --set override."""

_KEY_PART = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")


@dataclass(frozen=True)
class OverrideSchema:
    """The keys a document may hold, as far as overrides need to know.

    Attributes:
        top: Every top-level key, in the order error messages list them.
        tables: Per table (e.g. "planner"), its keys.
        arrays: Per array of tables (e.g. "drones"), the keys of each of its tables.
    """

    top: tuple[str, ...]
    tables: Mapping[str, tuple[str, ...]]
    arrays: Mapping[str, tuple[str, ...]]


def apply_overrides(
    data: Mapping[str, Any], overrides: Sequence[str], source: str, schema: OverrideSchema
) -> dict[str, Any]:
    """Return a deep copy of `data` with each "dotted.key=value" override set.

    Raises:
        ScenarioError: path "<override>": the override has no "=", or names a key that
            `schema` does not hold.
    """
    result = copy.deepcopy(dict(data))
    for override in overrides:
        key, value = split_override(override)
        parts = _parse_key(key)
        logger.debug("%s: override %s = %r", source, key, value)
        _check_key(parts, key, result, schema)
        target: Any = result
        for i, part in enumerate(parts[:-1]):
            following = parts[i + 1]
            if isinstance(part, int):
                target = target[part]
                continue
            if part not in target or not isinstance(target[part], (dict, list)):
                target[part] = [] if isinstance(following, int) else {}
            target = target[part]
        target[parts[-1]] = value
    return result


def blame_override(error: ScenarioError, overrides: Sequence[str]) -> ScenarioError:
    """`error` reported against the override that set its key, or `error` itself if none did."""
    for override in overrides:
        key = split_override(override)[0]
        if error.key == key or error.key.startswith((key + ".", key + "[")):
            return ScenarioError(OVERRIDE_SOURCE, error.key, error.expected, error.got)
    return error


def split_override(override: str) -> tuple[str, Any]:
    """'planner.horizon=20' -> ('planner.horizon', 20); the value as TOML, else a string."""
    key, sep, raw = override.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(OVERRIDE_SOURCE, override, "KEY=VALUE, e.g. planner.horizon=20")
    raw = raw.strip()
    try:
        value = tomllib.loads("v = " + raw)["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def _parse_key(key: str) -> list[str | int]:
    """'drones[2].goal' -> ['drones', 2, 'goal']."""
    parts: list[str | int] = []
    for piece in key.split("."):
        match = _KEY_PART.match(piece)
        if match is None:
            raise ScenarioError(
                OVERRIDE_SOURCE, key, "a dotted key such as planner.horizon or drones[0].goal"
            )
        parts.append(match.group(1))
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    return parts


def _unknown(key: str, bad: str, valid: Sequence[str], prefix: str) -> ScenarioError:
    return ScenarioError(OVERRIDE_SOURCE, key, known_key_expected(bad, valid, prefix))


def _check_key(
    parts: list[str | int], key: str, data: Mapping[str, Any], schema: OverrideSchema
) -> None:
    """Reject an override key that no document of `schema` could hold."""
    head = parts[0]
    if head not in schema.top:
        raise _unknown(key, str(head), schema.top, prefix="")
    assert isinstance(head, str)  # _parse_key starts every key with a name
    if head in schema.tables:
        valid = schema.tables[head]
        if len(parts) != 2 or not isinstance(parts[1], str):
            raise ScenarioError(
                OVERRIDE_SOURCE, key, f"{head}.<key> with <key> one of {', '.join(valid)}"
            )
        if parts[1] not in valid:
            raise _unknown(key, parts[1], valid, prefix=f"{head}.")
        return
    if head in schema.arrays:
        valid = schema.arrays[head]
        items = data.get(head)
        count = len(items) if isinstance(items, list) else 0
        if len(parts) != 3 or not isinstance(parts[1], int) or not isinstance(parts[2], str):
            raise ScenarioError(
                OVERRIDE_SOURCE, key, f"{head}[<index>].<key>, e.g. {head}[0].{valid[0]}"
            )
        if parts[1] >= count:
            raise ScenarioError(
                OVERRIDE_SOURCE, key, f"a {head[:-1]} index below {count} (the scenario's {head})"
            )
        if parts[2] not in valid:
            raise _unknown(key, parts[2], valid, prefix=f"{head}[{parts[1]}].")
        return
    if len(parts) != 1:
        raise ScenarioError(OVERRIDE_SOURCE, key, f"{head} is a plain value, not a table")
