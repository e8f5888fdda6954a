"""Vehicle local NED <-> the fleet frame (x north, y east, z up).

Each vehicle reports its position in its own local NED frame (north, east, down, origin where
its estimator started). The fleet frame is shared by all vehicles and the planner. A vehicle's
`offset` [m] is the position of its local NED origin in the fleet frame, so

    fleet = offset + (n, e, -d)        and        (n, e, d) = (x - ox, y - oy, -(z - oz)).

Velocities and accelerations only flip the vertical axis. All functions accept arrays of shape
(..., 3) and return new float arrays of the same shape.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

_FLIP = np.array([1.0, 1.0, -1.0])


def ned_to_fleet(position_ned: npt.ArrayLike, offset: npt.ArrayLike = (0.0, 0.0, 0.0)) -> Array:
    """Position [m] in the vehicle's local NED frame -> position [m] in the fleet frame."""
    return np.asarray(offset, float) + np.asarray(position_ned, float) * _FLIP


def fleet_to_ned(position: npt.ArrayLike, offset: npt.ArrayLike = (0.0, 0.0, 0.0)) -> Array:
    """Position [m] in the fleet frame -> position [m] in the vehicle's local NED frame."""
    return (np.asarray(position, float) - np.asarray(offset, float)) * _FLIP


def vector_ned_to_fleet(vector_ned: npt.ArrayLike) -> Array:
    """A free vector (velocity [m/s], acceleration [m/s^2]) from NED to the fleet frame."""
    return np.asarray(vector_ned, float) * _FLIP


def vector_fleet_to_ned(vector: npt.ArrayLike) -> Array:
    """A free vector (velocity [m/s], acceleration [m/s^2]) from the fleet frame to NED."""
    return np.asarray(vector, float) * _FLIP
