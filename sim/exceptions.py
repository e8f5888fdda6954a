"""Errors raised by the simulator: one base class, one leaf per cause, each saying how to fix it."""

from __future__ import annotations

from pathlib import Path

from flightmath.errors import ConfigFileError, SwarmGcsError


class SimError(SwarmGcsError):
    """Base class of every error the simulator raises."""


class SpawnError(SimError, ValueError):
    """A spawn cannot be placed as asked.

    Attributes:
        index: 0-based vehicle index of the spawn.
        field: The offending field of :class:`sim.fleet.Spawn`.
        value: The value given.
        expected: What would have been accepted.
    """

    def __init__(self, index: int, field: str, value: object, expected: str) -> None:
        self.index = index
        self.field = field
        self.value = value
        self.expected = expected
        super().__init__(f"spawn {index}: {field} = {value!r}, expected {expected}")


class ParamsError(SimError, ValueError):
    """A vehicle parameter is out of range.

    Attributes:
        name: The :class:`sim.params.VehicleParams` field.
        value: The value given.
        expected: The accepted range.
    """

    def __init__(self, name: str, value: object, expected: str) -> None:
        self.name = name
        self.value = value
        self.expected = expected
        super().__init__(f"vehicle parameter {name} = {value!r}, expected {expected}")


class ScenarioError(ConfigFileError, SimError, ValueError):
    """A scenario file cannot be read into spawns.

    Attributes:
        path: The scenario file.
        key: The TOML field at fault (e.g. ``drones[2].start``), also as ``field``.
        expected: What the field should hold.
        got: The value found, or None when not shown.
    """

    def __init__(self, path: str | Path, key: str, expected: str, got: object = None) -> None:
        super().__init__(Path(path), key, expected, got)

    @property
    def field(self) -> str:
        """The TOML field at fault: :attr:`key`, by the name this error gave it first."""
        return self.key
