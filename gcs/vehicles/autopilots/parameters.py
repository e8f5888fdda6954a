"""Parameters the station sets on a vehicle before it flies, written where needed and read back
(persisted on the vehicle), or the flight is refused naming the parameter.

Each adapter lists its own (`gcs.vehicles.autopilots.px4.REQUIRED_PARAMETERS`,
`gcs.vehicles.autopilots.ardupilot.REQUIRED_PARAMETERS`): among them those that make the
vehicle's own failsafe brake inside the envelope the planner is given.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

from gcs.exceptions import VehicleCommandError
from gcs.vehicles.autopilots.base import AutopilotChannel
from gcs.vehicles.autopilots.errors import AutopilotParameterError

logger = logging.getLogger(__name__)

_EPS = 1e-6


@dataclass(frozen=True)
class RequiredParameter:
    """A parameter the station sets before flying.

    Attributes:
        name: The autopilot's name for it.
        value: The value it writes when the one read is not acceptable.
        bits: Nonzero: only these bits must be set (the others are kept); 0: `value` exactly
            (or at most / at least / one of `allowed`, as the flags say).
        expected: The requirement in words (for the refusal).
        why: What the station needs it for.
        at_most: Any value in (0, `value`] will do.
        at_least: Any value from `value` up will do.
        allowed: Any of these values will do (besides `value`).
        integer: An integer parameter (else a float one).
    """

    name: str
    value: float
    bits: int
    expected: str
    why: str
    at_most: bool = False
    at_least: bool = False
    allowed: tuple[float, ...] = ()
    integer: bool = True

    def accepts(self, got: float) -> bool:
        if self.bits:
            return int(got) & self.bits == self.bits
        if self.at_most:
            return 0 < got <= self.value + _EPS
        if self.at_least:
            return got >= self.value - _EPS
        return abs(got - self.value) <= _EPS or any(abs(got - a) <= _EPS for a in self.allowed)

    def wanted(self, got: float) -> float:
        return int(got) | self.bits if self.bits else self.value


async def ensure(
    channel: AutopilotChannel, parameters: Sequence[RequiredParameter], autopilot: str
) -> dict[str, float]:
    """Read each of `parameters`, write it where it is not acceptable, read it back.

    Returns:
        Each parameter's value on the vehicle now (read, or written and read back).

    Raises:
        AutopilotParameterError: one could not be read, written, or did not read back as
            needed (named).
    """
    values: dict[str, float] = {}
    for p in parameters:
        try:
            got = await channel.get_param(p.name, p.integer)
        except VehicleCommandError as e:
            raise AutopilotParameterError(channel.index, p.name, p.expected, None, p.why) from e
        if p.accepts(got):
            values[p.name] = got
            continue
        logger.info(
            "vehicle %d (%s): %s %g -> %g (%s)",
            channel.index, autopilot, p.name, got, p.wanted(got), p.why,
        )  # fmt: skip
        try:
            await channel.set_param(p.name, p.wanted(got), p.integer)
            back = await channel.get_param(p.name, p.integer)
        except VehicleCommandError as e:
            raise AutopilotParameterError(channel.index, p.name, p.expected, got, p.why) from e
        if not p.accepts(back):
            raise AutopilotParameterError(channel.index, p.name, p.expected, back, p.why)
        values[p.name] = back
    return values
