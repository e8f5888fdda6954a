"""Errors raised by the simulator: one base class, one leaf per cause, each saying how to fix it."""

from __future__ import annotations

from flightmath.errors import SwarmGcsError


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
