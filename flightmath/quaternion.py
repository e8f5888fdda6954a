"""Unit quaternions [w, x, y, z] (body -> NED) and ZYX Euler angles [rad], as MAVLink sends them.

Written out rather than through ``scipy.spatial.transform.Rotation``: the simulator converts on
every ATTITUDE_QUATERNION it sends and every SET_ATTITUDE_TARGET it reads (50 Hz per vehicle),
and these closed forms take about 1 us where a ``Rotation`` takes about 30 us. The tests check
them against ``Rotation``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

UNIT_TOLERANCE = 0.01
"""Largest | |q| - 1 | accepted from a client before a quaternion is called non-unit."""


def quaternion_from_euler(
    roll: float, pitch: float, yaw: float
) -> tuple[float, float, float, float]:
    """Unit quaternion [w, x, y, z] rotating body to NED for ZYX Euler angles in [rad]."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quaternion(q: Sequence[float]) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) in [rad] of a quaternion [w, x, y, z].

    The quaternion is normalised first; pitch is clamped to [-pi/2, pi/2] at the singularity.

    Raises:
        ValueError: The quaternion is zero or not finite.
    """
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n == 0.0 or not math.isfinite(n):
        raise ValueError(f"quaternion {tuple(q)!r} has no direction; expected a unit quaternion")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def is_unit_quaternion(q: Sequence[float], tolerance: float = UNIT_TOLERANCE) -> bool:
    """True if q has four finite components and a norm within ``tolerance`` of 1."""
    if len(q) != 4 or not all(math.isfinite(c) for c in q):
        return False
    return abs(math.sqrt(sum(c * c for c in q)) - 1.0) <= tolerance


def wrap_pi(angle: float) -> float:
    """Angle in [rad] wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
