"""A scenario's or fleet file's [failsafe] table: what the vehicles' own failsafe does when
setpoints stop, as the planner's certificate bounds it (`planner.config.BrakingEnvelope`), for
every drone of `swarm-gcs plan` and `swarm-gcs sim` (the station fills it per vehicle from its
autopilot)::

    [failsafe]
    kind = "simulator"              # "simulator" | "px4": a preset | "none": not modelled
                                    # (default "none": DEFAULT_KIND)
    delay = 0.5                     # [s] optional: any field of the preset replaced
    horizontal_deceleration = 3.0   # [m/s^2]
    vertical_deceleration = 3.0     # [m/s^2]
    jerk = 4.0                      # [m/s^3]
    spread = 0.15                   # [m]

With "none" the certificate assumes that every vehicle flies its plans (the guarantee before
issue 23), and no other key may be given. It is the default while the envelopes cost what they
cost today (seed_custom planned with "simulator": no drone within its tolerance after 10 s,
4 of 5 after 20 s; replans 8 times slower): a scenario asks for them by naming a kind.

The types are checked by the one reader (planner/scenarios/reader.py) with the rest of the
file; what spans keys (a field with kind "none", an envelope that does not work) is checked
here, naming the key.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Literal

from annotated_types import Ge

from flightmath.errors import ConfigFileError
from planner.config import PX4_HOLD_DEFAULTS, SIMULATOR_HOLD, BrakingEnvelope, Expect, Positive
from planner.exceptions import ConfigurationError

Fail = Callable[..., ConfigFileError]
"""`fail(key, expected, got=None)`: the file's error, naming its source."""

Kind = Literal["simulator", "px4", "none"]
PRESETS: dict[str, BrakingEnvelope | None] = {
    "simulator": SIMULATOR_HOLD, "px4": PX4_HOLD_DEFAULTS, "none": None,
}
FIELDS = tuple(f.name for f in dataclasses.fields(BrakingEnvelope))
DEFAULT_KIND: Kind = "none"
"""The kind of a file whose [failsafe] table names none (scenario and fleet files alike)."""
DEFAULT_FAILSAFE = PRESETS[DEFAULT_KIND]
NonNegative = Annotated[float, Ge(0.0), Expect("a number >= 0")]


@dataclass(frozen=True, kw_only=True)
class FailsafeTable:
    """The [failsafe] table as written (kind None: the file's default kind)."""

    kind: Kind | None = None
    delay: NonNegative | None = None
    horizontal_deceleration: Positive | None = None
    vertical_deceleration: Positive | None = None
    jerk: Positive | None = None
    spread: NonNegative | None = None


def failsafe_of(table: FailsafeTable, default: Kind, fail: Fail) -> BrakingEnvelope | None:
    """The envelope of a file's [failsafe] `table` (None for kind "none"), its kind `default`
    where the table gives none; errors name the key."""
    kind = table.kind or default
    preset = PRESETS[kind]
    given = {k: getattr(table, k) for k in FIELDS if getattr(table, k) is not None}
    if preset is None:
        if given:
            key, value = next(iter(given.items()))
            raise fail(f"failsafe.{key}", 'no value with kind = "none"', value)
        return None
    try:
        return dataclasses.replace(preset, **given)
    except ConfigurationError as e:  # pragma: no cover - the types' bounds come first
        raise fail("failsafe", f"an envelope that works ({e})") from e
