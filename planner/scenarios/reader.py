"""The one reader of configuration files: TOML in, frozen dataclasses out, every mistake an
error that names the file, the dotted key, the value and what was expected.

A schema is a frozen dataclass whose fields are a file's keys: a field that is a dataclass is
a [table], a tuple of dataclasses an array of [[tables]], any other field a value, whose type
says what it expects: `bool`, `int`, `float` (finite), `str`, a `Literal`, bounds from
annotated_types (`Gt`, `Ge`, `Lt`, `Le`, `Interval`, `MinLen`, `Predicate`) and, where words
cannot be derived, `planner.config.Expect`. Scenario files (planner.scenarios.scenario) and
fleet files (gcs.config.fleet) are each a schema plus the checks that span keys.

`load` sets the `--set KEY=VALUE` overrides, converts with pydantic and translates its first
error: an unknown key gets its table's keys and a "did you mean" hint; a missing key what it
expects, "(required)"; a wrong value what its type expects; a table whose `__post_init__`
raised a ValueError (planner.exceptions.ConfigurationError) "settings that work together".
An override is a dotted key (`planner.horizon`, `drones[1].goal`) and a TOML value, or a bare
string when it is not one (`graph.kind=none`); an error at a key it set is blamed on
"<override>".
"""

from __future__ import annotations

import copy
import difflib
import functools
import json
import logging
import re
import tomllib
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any, TypeVar

from annotated_types import GroupedMetadata, MinLen

from flightmath.errors import ConfigFileError
from planner.config import Expect
from planner.exceptions import ScenarioError

logger = logging.getLogger(__name__)

T = TypeVar("T")
R = TypeVar("R")
E = TypeVar("E", bound=ConfigFileError)
Key = tuple[str | int, ...]
"""A key as parts: ("drones", 1, "goal") is drones[1].goal."""

OVERRIDE_SOURCE = "<override>"
"""The `path` of an error caused by a malformed or unknown --set override, or by its value."""


def read_toml(path: str | Path, error: type[ConfigFileError] = ScenarioError) -> dict[str, Any]:
    """The TOML document in `path`; `error` (key "<file>" or "<toml>") if unreadable."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise error(str(path), "<file>", "a readable UTF-8 TOML file", reason) from e
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise error(str(path), "<toml>", "valid TOML", str(e)) from e


def load(
    data: Mapping[str, Any],
    schema: type[T],
    build: Callable[[T, Mapping[str, Any]], R],
    source: str,
    error: type[ConfigFileError] = ScenarioError,
    overrides: Sequence[str] = (),
    raw: Sequence[tuple[str, str]] = (),
) -> R:
    """`build(typed, document)` of the document `data` with `overrides` set, read as `schema`;
    `raw` (table, key) pairs are left for `build` to check by hand in `document`.

    Raises:
        ConfigFileError: Of type `error`, naming `source` (or "<override>"), the key, the
            value and what was expected; `build` raises its own the same way.
    """
    document = apply_overrides(data, overrides, schema, source)
    without = {**document}
    for table, key in raw:
        if isinstance(without.get(table), Mapping):
            without[table] = {k: v for k, v in without[table].items() if k != key}
    try:
        return build(convert(without, schema, source, error), document)
    except ConfigFileError as e:
        blamed = blame_override(e, overrides)
        if blamed is e:
            raise
        raise blamed from e


def convert(
    data: Mapping[str, Any], schema: type[T], source: str, error: type[ConfigFileError]
) -> T:
    """`data` as an instance of `schema`, or `error` for the first mistake in it."""
    import pydantic  # here: importing a scenario's types should not cost pydantic's import

    try:
        # JSON mode: pydantic's strict mode takes a table for a dataclass only from JSON (in
        # Python mode it wants an instance); TOML's values are JSON's, bar dates.
        adapter = _adapter(schema)  # type: ignore[arg-type]  # a class is hashable
        return adapter.validate_json(json.dumps([data], default=str), strict=True)[0]
    except pydantic.ValidationError as e:
        found = e.errors()
        first = next((f for f in found if f["type"] == "unexpected_keyword_argument"), found[0])
        loc = tuple(first["loc"][1:])
        parts, kind, table = _locate(schema, loc)
        key = dotted(parts)
        if kind is None:
            prefix = key[: -len(str(parts[-1]))]
            expected = known_key_expected(str(parts[-1]), list(_keys(table)), prefix)
            raise error(source, key, expected) from e
        name = next((p for p in reversed(parts) if isinstance(p, str)), "")
        expected, got, cause = describe(kind, name), _value_at(data, parts), e
        if first["type"] == "value_error" and parts == loc:  # a table's __post_init__
            cause = first["ctx"]["error"]
            expected, got = f"settings that work together ({cause})", None
        elif first["type"] == "missing" and parts == loc:  # not a vector's item
            expected += " (required)"
        elif first["type"] == "finite_number" and "finite" not in expected:
            expected = "a finite number"
        raise error(source, key, expected, got) from cause


def describe(kind: Any, name: str) -> str:
    """What a key of type `kind` named `name` expects, in the words of its error message."""
    base, metadata = _unwrap(kind)
    for item in metadata:
        if isinstance(item, Expect):
            return item.text
    bounds = " and ".join(
        f"{symbol} {getattr(item, attr):g}"
        for item in metadata
        for attr, symbol in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<="))
        if hasattr(item, attr)
    )
    if typing.get_origin(base) is typing.Literal:
        return "one of " + " | ".join(f'"{c}"' for c in typing.get_args(base))
    if _is_table(base):
        return "a table"
    if _items(base) is not None:
        at_least_one = any(isinstance(m, MinLen) and m.min_length > 0 for m in metadata)
        return f"at least one [[{name}]] table" if at_least_one else f"a list of [[{name}]] tables"
    if base is float:
        return "a finite number " + bounds if bounds else "a number"
    words = {bool: "true or false", int: "an integer", str: "a string"}.get(base, f"a {base}")
    return words + (" " + bounds if bounds else "")


def known_key_expected(bad: str, valid: Sequence[str], prefix: str) -> str:
    """What an unknown key should have been: the valid keys, and the closest one."""
    close = difflib.get_close_matches(bad, valid, n=1, cutoff=0.6)
    hint = f"did you mean '{prefix}{close[0]}'? " if close else ""
    return f"a known key ({hint}valid: {', '.join(valid)})"


def dotted(parts: Key) -> str:
    """("drones", 1, "goal") -> "drones[1].goal"."""
    return "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in parts).lstrip(".")


# --------------------------------------------------------------------------------------------
# Overrides


def apply_overrides(
    data: Mapping[str, Any], overrides: Sequence[str], schema: type, source: str = ""
) -> dict[str, Any]:
    """A deep copy of `data` with each "dotted.key=value" override set (values unchecked).

    Raises:
        ScenarioError: path "<override>": the override has no "=", or names a key that no
            document of `schema` holds.
    """
    result = copy.deepcopy(dict(data))
    for override in overrides:
        key, value = split_override(override)
        parts = _parse_key(key)
        _check_key(parts, key, result, schema)
        logger.debug("%s: override %s = %r", source, key, value)
        target: Any = result
        for part, following in zip(parts[:-1], parts[1:]):
            if isinstance(part, str) and not isinstance(target.get(part), (dict, list)):
                target[part] = [] if isinstance(following, int) else {}
            target = target[part]
        target[parts[-1]] = value
    return result


def blame_override(error: E, overrides: Sequence[str]) -> E:
    """`error` reported against the override that set its key, or `error` itself if none did."""
    for override in overrides:
        key = split_override(override)[0]
        if error.key == key or error.key.startswith((key + ".", key + "[")):
            return type(error)(OVERRIDE_SOURCE, error.key, error.expected, error.got)
    return error


def split_override(override: str) -> tuple[str, Any]:
    """'planner.horizon=20' -> ('planner.horizon', 20); the value as TOML, else a string."""
    key, sep, text = override.partition("=")
    if not sep or not key.strip():
        raise ScenarioError(OVERRIDE_SOURCE, override, "KEY=VALUE, e.g. planner.horizon=20")
    try:
        return key.strip(), tomllib.loads("v = " + text.strip())["v"]
    except tomllib.TOMLDecodeError:
        return key.strip(), text.strip()


def _parse_key(key: str) -> Key:
    """'drones[2].goal' -> ('drones', 2, 'goal')."""
    parts: list[str | int] = []
    for piece in key.split("."):
        match = re.fullmatch(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)", piece)
        if match is None:
            raise ScenarioError(
                OVERRIDE_SOURCE, key, "a dotted key such as planner.horizon or drones[0].goal"
            )
        parts += [match.group(1), *(int(i) for i in re.findall(r"\d+", match.group(2)))]
    return tuple(parts)


def _check_key(parts: Key, key: str, data: Any, schema: type) -> None:
    """Reject an override key that names no value a document of `schema` could hold."""

    def fail(expected: str) -> ScenarioError:
        return ScenarioError(OVERRIDE_SOURCE, key, expected)

    kind: Any = schema
    table, table_at = schema, ""
    for i, part in enumerate((*parts, None)):  # None: past the last part
        at = dotted(parts[:i])
        if _is_table(kind):
            table, table_at = _unwrap(kind)[0], at
            if not isinstance(part, str):
                raise fail(f"{at}.<key> with <key> one of {', '.join(_keys(table))}")
            if part not in _keys(table):
                raise fail(known_key_expected(part, list(_keys(table)), at + "." if at else ""))
            kind, data = _keys(table)[part], data.get(part) if isinstance(data, Mapping) else None
        elif _items(kind) is not None:
            if not isinstance(part, int):
                first = next(iter(_keys(_unwrap(_items(kind))[0])))
                raise fail(f"{at}[<index>].<key>, e.g. {at}[0].{first}")
            count = len(data) if isinstance(data, list) else 0
            if part >= count:
                name = str(parts[i - 1])
                article = "an" if name[0] in "aeiou" else "a"
                raise fail(f"{article} {name[:-1]} index below {count} (the file's {name})")
            kind, data = _items(kind), data[part]
        elif part is not None:
            if i == 1:
                raise fail(f"{at} is a plain value, not a table")
            raise fail(f"{table_at}.<key> with <key> one of {', '.join(_keys(table))}")


# --------------------------------------------------------------------------------------------
# The schema's types


@functools.cache
def _adapter(schema: Any) -> Any:
    import pydantic

    # A config is taken only for a container; the dataclasses inside it inherit it.
    config = pydantic.ConfigDict(
        strict=True, extra="forbid", allow_inf_nan=False, arbitrary_types_allowed=True
    )
    return pydantic.TypeAdapter(tuple[schema], config=config)  # type: ignore[valid-type]


@functools.cache
def _keys(table: type) -> dict[str, Any]:
    """The keys of a table (a dataclass) and their types, in declaration order; a field with
    `metadata={"key": False}` is none (it is set from elsewhere)."""
    hidden = {f.name for f in fields(table) if not f.metadata.get("key", True)}
    hints = typing.get_type_hints(table, include_extras=True)
    return {name: kind for name, kind in hints.items() if name not in hidden}


def _unwrap(kind: Any) -> tuple[Any, list[Any]]:
    """A type without Annotated and Optional, and the Annotated metadata it had."""
    metadata: list[Any] = []
    while True:
        if typing.get_origin(kind) is typing.Annotated:
            kind, *extra = typing.get_args(kind)
            for item in extra:
                metadata.extend(item if isinstance(item, GroupedMetadata) else [item])
        elif typing.get_origin(kind) in (typing.Union, types.UnionType):
            kind = next(a for a in typing.get_args(kind) if a is not type(None))
        else:
            return kind, metadata


def _is_table(kind: Any) -> bool:
    return is_dataclass(_unwrap(kind)[0])


def _items(kind: Any) -> Any | None:
    """The tables of an array of tables (tuple[Table, ...]), or None for any other type."""
    args = typing.get_args(_unwrap(kind)[0])
    return args[0] if len(args) == 2 and args[1] is Ellipsis and _is_table(args[0]) else None


def _locate(schema: type, loc: Key) -> tuple[Key, Any, type]:
    """The key an error at `loc` is blamed on, its type (None: a key its table has not) and
    that table. A value is blamed whole: drones[1].goal, not drones[1].goal[2]."""
    kind: Any = schema
    table = schema
    for i, part in enumerate(loc):
        if _is_table(kind):
            table = _unwrap(kind)[0]
            if part not in _keys(table):
                return loc[: i + 1], None, table
            kind = _keys(table)[part]  # type: ignore[index]
        elif typing.get_args(base := _unwrap(kind)[0])[-1:] == (...,):  # a list
            kind = typing.get_args(base)[0]
        else:
            return loc[:i], kind, table
    return loc, kind, table


def _value_at(data: Any, parts: Key) -> Any:
    for part in parts:
        try:
            data = data[part]
        except (KeyError, IndexError, TypeError):
            return None
    return data
