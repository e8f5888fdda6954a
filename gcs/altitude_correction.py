"""The estimator's altitude held to the GPS's: a slow correction for baro drift.

PX4 SITL's EKF altitude (GLOBAL_POSITION_INT alt) drifts from the truth in flight: 0.4-0.6 m
low after a minute in SIH, with a 0.05 m noise, while the raw GPS altitude (GPS_RAW_INT) is
unbiased but noisy (0.4-0.6 m std at 8 Hz). Two vehicles drift alike, so their separation
survives, but a goal at 2 m is flown at 2.5 m. `AltitudeCorrection` low-passes the difference
GPS - EKF (a running mean over the first `tau` seconds, then a first-order filter of time
constant `tau` [s]: about 0.04 m of noise at tau = 10 s) and the station adds it to the
vehicle's altitude in the fleet frame (`station.gps_altitude_correction`).
"""

from __future__ import annotations

import math

TAU = 10.0
"""[s] Time constant of the correction."""
LIMIT = 3.0
"""[m] Largest correction believed (a GPS glitch beyond this is not followed)."""


class AltitudeCorrection:
    """Correction [m] to add to an estimator's altitude so that it follows the GPS's on average.

    Args:
        tau: Filter time constant [s].
        limit: Largest correction [m].
    """

    def __init__(self, tau: float = TAU, limit: float = LIMIT) -> None:
        self.tau = tau
        self.limit = limit
        self.value = 0.0
        self.samples = 0
        self._last_t = math.nan

    def observe(self, t: float, gps_altitude: float, estimated_altitude: float) -> float:
        """One GPS altitude [m AMSL] and the estimator's altitude [m AMSL] at time t [s]."""
        difference = gps_altitude - estimated_altitude
        if not math.isfinite(difference) or abs(difference) > self.limit:
            return self.value
        dt = t - self._last_t if math.isfinite(self._last_t) else 0.0
        self._last_t = t
        self.samples += 1
        alpha = max(1.0 / self.samples, min(1.0, max(dt, 0.0) / self.tau))
        self.value += alpha * (difference - self.value)
        return self.value
