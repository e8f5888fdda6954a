"""Commands: accelerations from a plan, and attitude + thrust from an acceleration (seed eq. 15).

The acceleration is in the fleet frame (x north, y east, z up) in [m/s^2]. Angles are the PX4 /
NED body convention: roll about body x (forward), pitch about body y (right), yaw about down,
ZYX order, in [rad]. The seed's eq. 15 labels its first angle Phi, but that angle is the pitch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

GRAVITY = 9.80665
"""Standard gravity in [m/s^2]."""


@dataclass(frozen=True)
class Attitude:
    """An attitude + thrust command.

    Attributes:
        roll: [rad], positive right wing down.
        pitch: [rad], positive nose up (so a negative pitch accelerates north at yaw 0).
        yaw: [rad], from north towards east.
        thrust: Specific thrust (thrust force over mass) in [m/s^2], >= 0.
    """

    roll: float
    pitch: float
    yaw: float
    thrust: float


def attitude_from_acceleration(a: Array, yaw: float = 0.0, g: float = GRAVITY) -> Attitude:
    """Attitude and specific thrust that produce acceleration `a` [m/s^2] (fleet frame) at `yaw`.

    Exact for any yaw: the body z axis is aligned with the specific force a - g_vec. The
    vertical component is clipped so the thrust never has to pull downwards.
    """
    ax, ay, az = float(a[0]), float(a[1]), float(a[2])
    fz = max(az + g, 1e-3 * g)
    c, s = math.cos(yaw), math.sin(yaw)
    forward = c * ax + s * ay  # acceleration along the heading
    right = -s * ax + c * ay  # acceleration to the right of the heading
    pitch = math.atan2(-forward, fz)
    roll = math.atan2(right, math.hypot(forward, fz))
    thrust = math.sqrt(ax * ax + ay * ay + fz * fz)
    return Attitude(roll=roll, pitch=pitch, yaw=yaw, thrust=thrust)


def acceleration_from_attitude(att: Attitude, g: float = GRAVITY) -> Array:
    """The inverse of `attitude_from_acceleration`: acceleration [m/s^2] in the fleet frame."""
    cr, sr = math.cos(att.roll), math.sin(att.roll)
    cp, sp = math.cos(att.pitch), math.sin(att.pitch)
    cy, sy = math.cos(att.yaw), math.sin(att.yaw)
    # Thrust acts along body -z (NED); its direction in NED is -R e3.
    north = -att.thrust * (cy * sp * cr + sy * sr)
    east = -att.thrust * (sy * sp * cr - cy * sr)
    up = att.thrust * cp * cr - g
    return np.array([north, east, up])


def quaternion_from_euler(roll: float, pitch: float, yaw: float) -> Array:
    """Quaternion [w, x, y, z] of the ZYX Euler angles [rad] (body to NED)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def euler_from_quaternion(q: Array) -> tuple[float, float, float]:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of quaternion [w, x, y, z]."""
    w, x, y, z = (float(v) for v in q)
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def accelerations_from_positions(w: Array, dt: float) -> Array:
    """The seed's commands: a(k) = (w(k+2) - 2 w(k+1) + w(k)) / T^2.

    Args:
        w: Positions, shape (N + 1, 3) [m], w[0] the current position.
        dt: Step T in [s].

    Returns:
        Shape (N, 3) [m/s^2]; the last step repeats the one before it.
    """
    a = (w[2:] - 2 * w[1:-1] + w[:-2]) / (dt * dt)
    return np.vstack([a, a[-1:]])


def clip_acceleration(a: Array, max_acc: float) -> Array:
    """Clip each axis to [-max_acc, max_acc] [m/s^2]."""
    return np.clip(a, -max_acc, max_acc)
