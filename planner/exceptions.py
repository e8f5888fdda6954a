"""The planner's exception tree: one base, one leaf per cause, messages that say the fix."""

from __future__ import annotations

from flightmath.errors import ConfigFileError, SwarmGcsError


class PlannerError(SwarmGcsError):
    """Base class of every error the planner package raises."""


class ScenarioError(ConfigFileError, PlannerError):
    """A scenario file (or a --set override) is malformed.

    Attributes:
        path: The scenario file, or "<override>" for a --set value.
        key: The dotted key at fault, e.g. "planner.horizon" or "drones[2].goal".
        expected: What the key should hold.
        got: The value found, or None when the key is missing.
    """


class ConfigurationError(PlannerError, ValueError):
    """Planner settings that cannot work together (e.g. a non-positive time step).

    A ValueError, so that the configuration reader reports it at the table whose
    `__post_init__` raised it (planner/scenarios/reader.py).
    """


class SolverError(PlannerError):
    """A local QP could not be solved (OSQP status other than solved)."""

    def __init__(self, problem: str, status: str) -> None:
        self.problem = problem
        self.status = status
        super().__init__(
            f"{problem} QP failed with OSQP status {status!r}; check max_acc > 0 and finite states"
        )


class TransportError(PlannerError):
    """A message between agents was lost or did not arrive before its deadline."""


class WireError(TransportError):
    """A message on the wire that cannot be taken (planner/protocol/wire_frame.py and the
    formats it frames): it is dropped and counted.

    Attributes:
        reason: One word for the drop counters: "magic", "version", "kind", "fleet", "shape",
            "nan", "malformed", "neighbour", "stale".
    """

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


class GeneratorError(PlannerError):
    """A scenario generator was asked for something it cannot make (planner/scenarios/generator.py).

    Attributes:
        parameter: The generator's parameter at fault, e.g. "drones" or "min_separation".
        value: The value given.
        expected: What the parameter should hold.
    """

    def __init__(self, parameter: str, value: object, expected: str) -> None:
        self.parameter = parameter
        self.value = value
        self.expected = expected
        super().__init__(f"{parameter} = {value!r}: expected {expected}")
