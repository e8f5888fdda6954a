"""The one error base of swarm-gcs and the config-file error every package's files share.

Each package keeps its own base (``PlannerError``, ``SimError``, ``GcsError``) as a subclass of
:class:`SwarmGcsError`, so a caller can catch one package or all three.
"""

from __future__ import annotations

from pathlib import Path


class SwarmGcsError(Exception):
    """Base class of every error swarm-gcs raises."""


class ConfigFileError(SwarmGcsError):
    """A configuration file (scenario, fleet file) or an override of one is malformed.

    Attributes:
        path: The file, or a stand-in such as "<override>" for a command-line value.
        key: The dotted key at fault, e.g. "planner.horizon" or "drones[2].goal".
        expected: What the key should hold.
        got: The value found, or None when the key is missing (or the value is not shown).
    """

    def __init__(self, path: str | Path, key: str, expected: str, got: object = None) -> None:
        self.path = path
        self.key = key
        self.expected = expected
        self.got = got
        detail = f"{path}: {key}: expected {expected}"
        if got is not None:
            detail += f", got {got!r}"
        super().__init__(detail)
