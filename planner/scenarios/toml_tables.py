"""Reading a TOML file and validating its tables, leaf by leaf, with errors that name the key.

Shared by the scenario format (`planner.scenarios.scenario`) and the ground station's fleet file
(`gcs.config.fleet`), which raises its own exception class by overriding `TableParser.error`.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.exceptions import ScenarioError

Array = npt.NDArray[np.float64]


def read_toml(path: str | Path) -> dict[str, Any]:
    """The TOML document in `path`; ScenarioError (key "<file>" or "<toml>") if unreadable."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        reason = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise ScenarioError(source, "<file>", "a readable UTF-8 TOML file", reason) from e
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(source, "<toml>", "valid TOML", str(e)) from e


def known_key_expected(bad: str, valid: Sequence[str], prefix: str) -> str:
    """What an unknown key should have been: the valid keys, and the closest one."""
    close = difflib.get_close_matches(bad, valid, n=1, cutoff=0.6)
    hint = f"did you mean '{prefix}{close[0]}'? " if close else ""
    return f"a known key ({hint}valid: {', '.join(valid)})"


class TableParser:
    """Leaf validators of a TOML document, naming `source` in every error.

    Subclasses raise their own exception class by overriding `error`.
    """

    def __init__(self, source: str) -> None:
        self.source = source

    def error(self, key: str, expected: str, got: object = None) -> Exception:
        return ScenarioError(self.source, key, expected, got)

    def check_keys(self, table: Mapping[str, Any], valid: Sequence[str], prefix: str) -> None:
        for key in table:
            if key not in valid:
                raise self.error(prefix + key, known_key_expected(key, valid, prefix))

    def table(self, value: Any, key: str) -> Mapping[str, Any]:
        if not isinstance(value, Mapping):
            raise self.error(key, "a table", value)
        return value

    def number(self, value: Any, key: str, positive: bool = False) -> float:
        """A finite float; an int is fine, a bool is not."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, "a number" + (" > 0" if positive else ""), value)
        number = float(value)
        if not math.isfinite(number):
            raise self.error(key, "a finite number", value)
        if positive and number <= 0:
            raise self.error(key, "a number > 0", value)
        return number

    def bounded(
        self,
        value: Any,
        key: str,
        low: float | None = None,
        high: float | None = None,
        low_open: bool = False,
    ) -> float:
        """A finite number within [low, high] (or (low, high] with `low_open`)."""
        ok = not isinstance(value, bool) and isinstance(value, (int, float))
        number = float(value) if ok else math.nan
        if ok and math.isfinite(number):
            below = low is not None and (number <= low if low_open else number < low)
            above = high is not None and number > high
            if not below and not above:
                return number
        bounds = []
        if low is not None:
            bounds.append((">" if low_open else ">=") + f" {low:g}")
        if high is not None:
            bounds.append(f"<= {high:g}")
        raise self.error(
            key, "a finite number" + (" " + " and ".join(bounds) if bounds else ""), value
        )

    def integer(self, value: Any, key: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, "an integer", value)
        return value

    def string(self, value: Any, key: str) -> str:
        if not isinstance(value, str):
            raise self.error(key, "a string", value)
        return value

    def choice(self, value: Any, key: str, choices: Sequence[str]) -> str:
        if not isinstance(value, str) or value not in choices:
            raise self.error(key, "one of " + " | ".join(f'"{c}"' for c in choices), value)
        return value

    def vector(self, value: Any, key: str) -> Array:
        """A position: a list of 3 finite numbers [m]."""
        expected = "a list of 3 finite numbers [x, y, z] in [m]"
        if not isinstance(value, list) or len(value) != 3:
            raise self.error(key, expected, value)
        for item in value:
            if isinstance(item, bool) or not isinstance(item, (int, float)):
                raise self.error(key, expected, value)
            if not math.isfinite(item):
                raise self.error(key, expected, value)
        return np.array(value, dtype=float)
