"""A scenario's [failsafe] table: what the vehicles' own failsafe does when setpoints stop, as
the planner's certificate bounds it (`planner.config.BrakingEnvelope`), for every drone of
`swarm-gcs plan` and `swarm-gcs sim` (the station fills it per vehicle from its autopilot)::

    [failsafe]
    kind = "simulator"    # "simulator" (default) | "px4": a preset | "none": not modelled
    delay = 0.5           # [s] optional: any field of the preset replaced
    horizontal = 3.0      # [m/s^2]
    vertical = 3.0        # [m/s^2]
    jerk = 4.0            # [m/s^3]
    spread = 0.15         # [m]

With "none" the certificate assumes that every vehicle flies its plans (the guarantee before
issue 23), and no other key may be given.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

from planner.config import PX4_HOLD_DEFAULTS, SIMULATOR_HOLD, BrakingEnvelope
from planner.exceptions import ConfigurationError
from planner.scenarios.toml_tables import TableParser

PRESETS: dict[str, BrakingEnvelope | None] = {
    "simulator": SIMULATOR_HOLD, "px4": PX4_HOLD_DEFAULTS, "none": None,
}
FIELDS = tuple(f.name for f in dataclasses.fields(BrakingEnvelope))
FAILSAFE_KEYS = ("kind", *FIELDS)
DEFAULT_FAILSAFE = SIMULATOR_HOLD


def parse_failsafe(parser: TableParser, table: Mapping[str, Any]) -> BrakingEnvelope | None:
    """The [failsafe] table's envelope (None for kind "none"); errors name the key."""
    parser.check_keys(table, FAILSAFE_KEYS, "failsafe.")
    kind = parser.choice(table.get("kind", "simulator"), "failsafe.kind", tuple(PRESETS))
    preset = PRESETS[kind]
    given = [k for k in FIELDS if k in table]
    if preset is None:
        if given:
            raise parser.error(f"failsafe.{given[0]}", 'no value with kind = "none"',
                               table[given[0]])
        return None
    values = {k: parser.number(table[k], f"failsafe.{k}") for k in given}
    try:
        return dataclasses.replace(preset, **values)
    except ConfigurationError as e:
        raise parser.error("failsafe", f"an envelope that works ({e})") from e
