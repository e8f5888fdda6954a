"""The planner's exception tree: one base, one leaf per cause, messages that say the fix."""

from __future__ import annotations


class PlannerError(Exception):
    """Base class of every error the planner package raises."""


class ScenarioError(PlannerError):
    """A scenario file (or a --set override) is malformed.

    Attributes:
        path: The scenario file, or "<override>" for a --set value.
        key: The dotted key at fault, e.g. "planner.horizon" or "drones[2].goal".
        expected: What the key should hold.
    """

    def __init__(self, path: str, key: str, expected: str, got: object = None) -> None:
        self.path = path
        self.key = key
        self.expected = expected
        self.got = got
        detail = f"{path}: {key}: expected {expected}"
        if got is not None:
            detail += f", got {got!r}"
        super().__init__(detail)


class ConfigurationError(PlannerError):
    """Planner settings that cannot work together (e.g. a non-positive time step)."""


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
