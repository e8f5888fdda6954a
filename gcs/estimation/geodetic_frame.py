"""Global positions (WGS84 latitude, longitude, altitude AMSL) -> the fleet frame.

Each PX4 runs its own EKF with its own local origin, set where it first had a GPS fix; two
vehicles' local positions disagree by up to ~0.7 m even when both are right about where they
are globally. With a fleet `origin` the station therefore reads every vehicle's global position
(GLOBAL_POSITION_INT, within a few centimetres of the truth horizontally in SIH) and converts it
with pymap3d's geodesy into the one fleet frame (x north, y east, z up from the origin), so the
vehicles' positions are compared in one frame rather than through configured offsets.

Setpoints need no conversion back: the station sends attitude + thrust, whose axes (north, east,
down) are the same in every vehicle's local frame.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pymap3d

Array = npt.NDArray[np.float64]


def geodetic_to_fleet(
    lat_deg: float, lon_deg: float, alt_m: float, origin: tuple[float, float, float]
) -> Array:
    """The fleet-frame position [m] (x north, y east, z up) of a point given in WGS84
    (latitude, longitude [deg], altitude [m] AMSL); `origin` is the fleet frame's (lat [deg],
    lon [deg], alt [m] AMSL). NaN in, NaN out."""
    n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, *origin)
    return np.array([float(n), float(e), -float(d)])


def fleet_to_geodetic(
    position: npt.ArrayLike, origin: tuple[float, float, float]
) -> tuple[float, float, float]:
    """Inverse of `geodetic_to_fleet`: (lat [deg], lon [deg], alt [m] AMSL)."""
    x, y, z = (float(c) for c in np.asarray(position, float))
    lat, lon, alt = pymap3d.ned2geodetic(x, y, -z, *origin)
    return float(lat), float(lon), float(alt)
