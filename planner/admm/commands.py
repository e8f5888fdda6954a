"""Commands from a plan: the seed's accelerations from planned positions.

Positions in the fleet frame (x north, y east, z up) in [m], accelerations in [m/s^2]. Turning
an acceleration into attitude + thrust (the seed's eq. 15) is shared with the simulator and
lives in :mod:`flightmath.attitude`.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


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
