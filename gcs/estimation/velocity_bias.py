"""A velocity that agrees with the positions flown: the reported velocity's slow error removed.

PX4 SITL's EKF reported velocities that were off by a slowly wandering 0.2-0.9 m/s for seconds
at a time while its positions (local and global alike) moved as SIH's truth did: the station's
damping term then pushed the vehicle away from its goal and it wandered 0.3-0.5 m around it.
The positions are what the separation is promised on, so their rate is trusted at low
frequencies and the reported velocity at high ones: a second-order complementary filter

    p_hat' = v_reported + b + k1 (p - p_hat)
    b'     = k2 (p - p_hat)

with k1 = 2 zeta omega and k2 = omega^2 (bandwidth `omega` [rad/s], damping `zeta`) tracks the
velocity bias b [m/s], and the corrected velocity is v_reported + b. A constant bias is removed
exactly; quantised or noisy positions enter only through the bandwidth.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

BANDWIDTH = 2.0
"""[rad/s] Below this the positions' rate is trusted, above it the reported velocity."""
DAMPING = 0.7
MAX_GAP = 0.5
"""[s] After a longer silence the filter starts again from the position (the bias is kept)."""
LIMIT = 2.0
"""[m/s] Largest bias per axis (a larger disagreement is a fault, not a bias)."""


class VelocityBiasObserver:
    """Tracks the bias of one vehicle's reported velocity against its positions (fleet frame).

    Args:
        bandwidth: Filter bandwidth omega [rad/s].
        damping: Filter damping zeta.
    """

    def __init__(self, bandwidth: float = BANDWIDTH, damping: float = DAMPING) -> None:
        self.k1 = 2.0 * damping * bandwidth
        self.k2 = bandwidth * bandwidth
        self.bias = np.zeros(3)
        self._estimate: Array | None = None  # p_hat [m]
        self._t = -np.inf

    def observe(self, t: float, position: Array, velocity: Array) -> Array:
        """Feed the sample taken at t [s] (repeated t: no update); returns the corrected
        velocity [m/s]."""
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(velocity))):
            return np.asarray(velocity, float)
        if t <= self._t:
            return velocity + self.bias
        dt, self._t = t - self._t, t
        if self._estimate is None or dt > MAX_GAP:
            self._estimate = np.array(position, float)
            return velocity + self.bias
        # integrate over dt, then correct with the innovation (semi-implicit, stable for
        # k1 dt < 2 and any positive k2 dt^2 below that)
        predicted = self._estimate + (velocity + self.bias) * dt
        innovation = position - predicted
        self._estimate = predicted + min(1.0, self.k1 * dt) * innovation
        self.bias = np.clip(self.bias + self.k2 * dt * innovation, -LIMIT, LIMIT)
        return velocity + self.bias
