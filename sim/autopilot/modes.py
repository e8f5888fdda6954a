"""PX4 flight modes and their MAVLink ``custom_mode`` encoding.

PX4 packs its mode into HEARTBEAT.custom_mode as ``main_mode << 16 | sub_mode << 24``
(``px4_custom_mode.h``); MAV_CMD_DO_SET_MODE carries the main mode in param2 and the
sub mode in param3. Only the modes this simulator flies are listed.
"""

from __future__ import annotations

import enum

# PX4 main modes (px4_custom_mode.h: PX4_CUSTOM_MAIN_MODE_*)
MAIN_MANUAL = 1
MAIN_ALTCTL = 2
MAIN_POSCTL = 3
MAIN_AUTO = 4
MAIN_ACRO = 5
MAIN_OFFBOARD = 6
MAIN_STABILIZED = 7

# PX4 AUTO sub modes (PX4_CUSTOM_SUB_MODE_AUTO_*)
SUB_AUTO_READY = 1
SUB_AUTO_TAKEOFF = 2
SUB_AUTO_LOITER = 3
SUB_AUTO_MISSION = 4
SUB_AUTO_RTL = 5
SUB_AUTO_LAND = 6


class Mode(enum.Enum):
    """A flight mode the simulated vehicle can be in; the value is its (main, sub) pair."""

    HOLD = (MAIN_AUTO, SUB_AUTO_LOITER)
    TAKEOFF = (MAIN_AUTO, SUB_AUTO_TAKEOFF)
    LAND = (MAIN_AUTO, SUB_AUTO_LAND)
    POSCTL = (MAIN_POSCTL, 0)
    OFFBOARD = (MAIN_OFFBOARD, 0)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT.custom_mode value PX4 reports for this mode."""
        return encode_custom_mode(self.main, self.sub)


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode from a main and sub mode (main in bits 16-23, sub in bits 24-31)."""
    return ((int(main) & 0xFF) << 16) | ((int(sub) & 0xFF) << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) from a PX4 custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def mode_from_px4(main: int, sub: int) -> Mode | None:
    """The simulator mode for a PX4 (main, sub) pair, or None if it does not fly it.

    AUTO without a sub mode (or with READY) is taken as HOLD, as PX4 does for a bare AUTO request.
    """
    if main == MAIN_AUTO and sub in (0, SUB_AUTO_READY):
        return Mode.HOLD
    for mode in Mode:
        if mode.main == main and (mode.main != MAIN_AUTO or mode.sub == sub):
            return mode
    return None
