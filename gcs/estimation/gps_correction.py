"""The estimator's position held to the GPS's on average: a slow correction for EKF drift.

PX4 SITL's EKF (GLOBAL_POSITION_INT) drifts from SIH's truth in flight while the raw GPS
(GPS_RAW_INT) stays unbiased but noisy. Measured here on one hovering PX4 for 100 s:

- altitude: the EKF 0.25 m (up to 0.6 m after a minute) off with 0.07 m of noise, the GPS
  unbiased with 0.5 m of noise at 8 Hz (baro drift);
- horizontally: the EKF wanders 0.29 m rms off the truth (6-s means up to 0.55 m, changing
  within seconds), the GPS 6-s means within 0.07 m (0.14-0.2 m of noise per axis). A first-
  order filter of GPS - EKF with time constant tau leaves, at tau = 1 / 2 / 3 s, 0.11 / 0.15 /
  0.18 m rms (6-s means within 0.12 / 0.20 / 0.25 m), but moves the position it corrects at
  0.27 / 0.14 / 0.10 m/s rms, noise that the station's controller chases. 2 s it is: two PX4s
  swapping under `serve` then end 0.07-0.41 m from their goals on the truth (6-s means, three
  runs; 1 s: 0.09-0.33, 3 s: 0.05-0.49, uncorrected 0.11-0.63 over seven).

On the ground both agree to 0.05 m. In the air, without the correction, goals (and, where
two estimates drift apart, separations) hold only in the estimates. `GpsCorrection`
low-passes the difference GPS - EKF (a running mean over the first `tau` seconds, then a
first-order filter of time constant `tau` [s], horizontal and vertical apart) and the station
adds it to the vehicle's position in the fleet frame (`station.gps_correction`). A real GPS's
error is itself slow (multipath, atmosphere), which the EKF already follows: there the
correction only adds GPS noise, so it is off by default.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from gcs.config.station import GPS_CORRECTIONS
from gcs.estimation.geodetic_frame import geodetic_to_fleet

Array = npt.NDArray[np.float64]

TAU_HORIZONTAL = 2.0
"""[s] Time constant of the horizontal correction."""
TAU_VERTICAL = 10.0
"""[s] Time constant of the vertical one (the GPS altitude is three times noisier)."""
LIMIT = 3.0
"""[m] Largest difference believed (a GPS glitch beyond this is not followed)."""
MAX_STEP = 0.5
"""[s] Longest time one sample stands for: after a gap (no fix, or fixes rejected) the next
fix is one sample, not the whole correction."""
FIX_3D = 3
"""MAVLink GPS_FIX_TYPE_3D_FIX: fixes below it (none, 2-D) are not followed."""
AXES = GPS_CORRECTIONS[1:]
"""What the correction holds to the GPS (`station.gps_correction`, besides "off")."""


class GpsCorrection:
    """Correction [m] (x north, y east, z up) to add to an estimator's position so that it
    follows the GPS's on average.

    Args:
        axes: "position" (all three) or "altitude" (z only).
        tau_horizontal: Filter time constant [s] for x and y.
        tau_vertical: And for z.
        limit: Largest difference [m] per axis.
    """

    def __init__(
        self,
        axes: str = "position",
        tau_horizontal: float = TAU_HORIZONTAL,
        tau_vertical: float = TAU_VERTICAL,
        limit: float = LIMIT,
    ) -> None:
        if axes not in AXES:
            raise ValueError(f"axes = {axes!r}: expected one of {AXES}")
        self.axes = axes
        self.tau = np.array([tau_horizontal, tau_horizontal, tau_vertical])
        self.limit = limit
        self.value = np.zeros(3)
        self.samples = 0
        self._last_t = math.nan

    def observe(
        self,
        t: float,
        gps: tuple[float, float, float],
        estimate: tuple[float, float, float],
        fix_type: int = FIX_3D,
    ) -> Array:
        """One GPS fix of `fix_type` (MAVLink GPS_FIX_TYPE) and the estimator's position at
        time t [s], each (latitude [deg], longitude [deg], altitude [m] AMSL); returns the
        correction."""
        dt = t - self._last_t if math.isfinite(self._last_t) else 0.0
        self._last_t = t
        difference = geodetic_to_fleet(*gps, estimate)  # the GPS's offset from the estimate
        if self.axes == "altitude":
            difference[:2] = 0.0
        if (
            fix_type < FIX_3D
            or not np.isfinite(difference).all()
            or np.abs(difference).max() > self.limit
        ):
            return self.value.copy()
        self.samples += 1
        step = min(max(dt, 0.0), MAX_STEP)
        alpha = np.maximum(1.0 / self.samples, np.minimum(1.0, step / self.tau))
        self.value = self.value + alpha * (difference - self.value)
        return self.value.copy()
