"""Attitude + thrust from an acceleration (the seed's eq. 15), and the forward model back.

The acceleration is in the fleet frame (x north, y east, z up) in [m/s^2]; a NED caller flips
z. Angles are the PX4 / NED body convention: roll about body x (forward), pitch about body y
(right), yaw about down, ZYX order, in [rad]. The seed's eq. 15 labels its first angle Phi, but
that angle is the pitch.

Both the station (setpoints from a plan, :func:`attitude_from_acceleration`) and the simulator
(its own position controller, the same conversion on plain floats: :func:`tilt_and_thrust`)
turn accelerations into attitude + thrust, and a specific thrust into a PX4 normalised thrust
with :func:`normalised_thrust`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy loads only where the forward model runs (see below)
    import numpy as np
    import numpy.typing as npt

    Array = npt.NDArray[np.float64]
    Vector = Sequence[float] | Array

GRAVITY = 9.80665
"""Standard gravity in [m/s^2]."""

MIN_LIFT = 1e-3
"""Smallest vertical specific force, as a fraction of g, that the thrust is asked to give: an
acceleration downwards faster than gravity is clipped rather than flown upside down."""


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


def attitude_from_acceleration(a: Vector, yaw: float = 0.0, g: float = GRAVITY) -> Attitude:
    """Attitude and specific thrust that produce acceleration `a` [m/s^2] (fleet frame) at `yaw`.

    Exact for any yaw: the body z axis is aligned with the specific force a - g_vec. The
    vertical component is clipped to at least ``MIN_LIFT * g`` so the thrust never has to pull
    downwards.

    Args:
        a: Acceleration (x north, y east, z up) in [m/s^2].
        yaw: Heading in [rad], from north towards east.
        g: Gravity in [m/s^2].
    """
    roll, pitch, thrust = tilt_and_thrust(float(a[0]), float(a[1]), float(a[2]), yaw, g)
    return Attitude(roll=roll, pitch=pitch, yaw=yaw, thrust=thrust)


def tilt_and_thrust(
    ax: float, ay: float, az: float, yaw: float, g: float = GRAVITY
) -> tuple[float, float, float]:
    """Roll, pitch [rad] and specific thrust [m/s^2] of :func:`attitude_from_acceleration`.

    The same conversion on plain floats (acceleration x north, y east, z up in [m/s^2]),
    without building an :class:`Attitude`: the simulator runs it in every vehicle's 50 Hz
    position controller.
    """
    fz = max(az + g, MIN_LIFT * g)
    c, s = math.cos(yaw), math.sin(yaw)
    forward = c * ax + s * ay  # acceleration along the heading
    right = -s * ax + c * ay  # acceleration to the right of the heading
    pitch = math.atan2(-forward, fz)
    roll = math.atan2(right, math.hypot(forward, fz))
    return roll, pitch, math.sqrt(ax * ax + ay * ay + fz * fz)


def acceleration_from_attitude(att: Attitude, g: float = GRAVITY) -> Array:
    """The forward model: acceleration [m/s^2] (fleet frame, z up) that `att` produces.

    The specific thrust acts along body -z, whose direction in NED is -R e3 for the ZYX
    body-to-NED rotation R. Written out (about 2 us) rather than through scipy's ``Rotation``
    (about 50 us): fake vehicles in the tests integrate it at every step; the tests check it
    against ``Rotation``.
    """
    import numpy as np  # here, so that the simulator, which never calls it, loads no numpy

    cr, sr = math.cos(att.roll), math.sin(att.roll)
    cp, sp = math.cos(att.pitch), math.sin(att.pitch)
    cy, sy = math.cos(att.yaw), math.sin(att.yaw)
    north = -att.thrust * (cy * sp * cr + sy * sr)
    east = -att.thrust * (sy * sp * cr - cy * sr)
    up = att.thrust * cp * cr - g
    return np.array([north, east, up])


def normalised_thrust(specific_thrust: float, hover_thrust: float, g: float = GRAVITY) -> float:
    """PX4 normalised thrust in [0, 1] for a specific thrust [m/s^2].

    With a thrust linear in the normalised command, ``hover_thrust`` (the command that holds
    altitude) gives g, so the command is ``hover_thrust * specific_thrust / g``, clipped.
    """
    return min(1.0, max(0.0, hover_thrust * specific_thrust / g))
