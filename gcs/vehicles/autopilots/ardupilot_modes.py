"""ArduCopter's vocabulary: its custom modes (HEARTBEAT custom_mode), those modes in the
station's (MAVSDK's) names, and its EKF_STATUS_REPORT flags."""

from __future__ import annotations

import enum


class CopterMode(enum.IntEnum):
    """ArduCopter's custom modes (HEARTBEAT custom_mode)."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    CIRCLE = 7
    LAND = 9
    DRIFT = 11
    SPORT = 13
    FLIP = 14
    AUTOTUNE = 15
    POSHOLD = 16
    BRAKE = 17
    THROW = 18
    AVOID_ADSB = 19
    GUIDED_NOGPS = 20
    SMART_RTL = 21


STATION_MODE_NAMES = {
    CopterMode.GUIDED: "OFFBOARD",
    CopterMode.GUIDED_NOGPS: "OFFBOARD",
    CopterMode.LOITER: "HOLD",
    CopterMode.BRAKE: "HOLD",
    CopterMode.POSHOLD: "HOLD",
    CopterMode.LAND: "LAND",
    CopterMode.RTL: "RETURN_TO_LAUNCH",
    CopterMode.SMART_RTL: "RETURN_TO_LAUNCH",
}
"""ArduCopter modes in the station's (MAVSDK's) vocabulary; others keep ArduCopter's name."""


class EkfFlags(enum.IntFlag):
    """EKF_STATUS_REPORT flags (MAVLink ESTIMATOR_STATUS_FLAGS)."""

    ATTITUDE = 1
    VELOCITY_HORIZ = 2
    VELOCITY_VERT = 4
    POS_HORIZ_REL = 8
    POS_HORIZ_ABS = 16
    POS_VERT_ABS = 32
    POS_VERT_AGL = 64
    CONST_POS_MODE = 128
    PRED_POS_HORIZ_REL = 256
    PRED_POS_HORIZ_ABS = 512
    UNINITIALIZED = 1024
    GPS_GLITCH = 32768
