"""Offset-free tracking: a disturbance state per vehicle, observed from its velocities and
taken off its commands (fleet frame).

The tracking law `a = a_ref + Kp e + Kd e_v` (gcs.streaming.setpoints) leaves a constant
disturbance d (a hover thrust a few percent off, an attitude estimate bias, a steady push) as
a constant position error e = d / Kp, and the planner, which replans from the measured state
every round, absorbs that error instead of removing it (ArduCopter SITL sat 0.20 m above its
goal with hover_thrust 0.38 and 0.94 m with 0.45; an integral of the error against plans that
restart at the vehicle every round grew too slowly to help). The vehicle is modelled as

    v' = a_sent(t - L) + d,     d' = 0

(a_sent the acceleration the setpoint stands for, L the vehicle's response lag,
`ObserverSettings.lag`), and d is observed from the reported velocities by

    v_hat' = a_sent(t - L) + d_hat + l1 (v - v_hat),     d_hat' = l2 (v - v_hat)

(l1 = 2 omega, l2 = omega^2: a double pole at -omega), d_hat taken off the next commands. At
rest the commands are constant, so whatever L, d_hat settles on d exactly and the vehicle on
its plan: the error left at rest is learnt (the former acceleration-bias observer learnt only
from samples near hover, from differentiated velocities, without the lag, and not at all
vertically). `a_sent` is what the attitude and thrust sent produce (their tilt and thrust
clips included, at the hover thrust in use), so a saturated command does not wind the
estimate up. Bounded per axis by `limit` [m/s^2]; reset when the vehicle stops flying its
plan in offboard (a mode change), so that it never resumes with another mode's disturbance.
"""

from __future__ import annotations

import bisect
import logging
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

MAX_GAP = 0.5
"""[s] After a longer silence the observer starts again from the velocity (keeping d_hat)."""
KEEP = 100
"""Commands kept: at least this many (2 s at 50 Hz: more than any lag measured)."""


@dataclass(frozen=True)
class ObserverSettings:
    """The disturbance observer.

    Attributes:
        enabled: Observe the disturbance and take it off the commands.
        bandwidth: omega [rad/s]: a constant disturbance is learnt within about 3 / omega.
        limit: Largest estimate per axis, horizontal and vertical [m/s^2].
        lag: L [s], the vehicle's response lag: a command sent at t acts from t + L (the
            simulator's attitude and thrust lags with its telemetry's age, 0.05-0.07 s; at
            rest any L gives the same estimate).
    """

    enabled: bool = True
    bandwidth: float = 1.5
    limit: tuple[float, float] = (2.0, 3.0)
    lag: float = 0.06


class DisturbanceObserver:
    """One vehicle's disturbance estimate d_hat [m/s^2] (fleet frame).

    Args:
        settings: Bandwidth and bounds.
        index: The vehicle's index (for the logs).
    """

    def __init__(self, settings: ObserverSettings, index: int = 0) -> None:
        self.settings = settings
        self.index = index
        self.value = np.zeros(3)
        """[m/s^2] d_hat, taken off the commands (a new array at each update)."""
        self.l1 = 2.0 * settings.bandwidth
        self.l2 = settings.bandwidth**2
        h, z = settings.limit
        self._bound = (h, h, z)
        # plain floats: numpy's per-operation overhead on 3-vectors made it 35 us a setpoint
        # (50 vehicles at 50 Hz: 9 % of a core of the streamer's), 3-vectors as tuples
        self._d = (0.0, 0.0, 0.0)
        self._times: list[float] = []
        self._commands: list[tuple[float, float, float]] = []
        self._v_hat: tuple[float, float, float] | None = None
        self._t = -math.inf

    @property
    def active(self) -> bool:
        """It observes (the vehicle flies its plan in offboard)."""
        return self._v_hat is not None

    def reset(self, reason: str) -> None:
        """Forget the estimate (a mode change: the disturbance it holds may be another's)."""
        if self._v_hat is not None and any(self._d):
            logger.info(
                "vehicle %d: disturbance estimate %s m/s^2 reset (%s)",
                self.index, [round(d, 3) for d in self._d], reason,
            )  # fmt: skip
        self._d = (0.0, 0.0, 0.0)
        self.value = np.zeros(3)
        self._v_hat = None
        self._times.clear()
        self._commands.clear()

    def command(self, t: float, acceleration: Array) -> None:
        """The acceleration [m/s^2] the setpoint sent at t [s] stands for."""
        a = (float(acceleration[0]), float(acceleration[1]), float(acceleration[2]))
        times = self._times
        if times and t <= times[-1]:
            self._commands[-1] = a
            return
        times.append(t)
        self._commands.append(a)
        if len(times) > 2 * KEEP:
            del times[:KEEP], self._commands[:KEEP]

    def observe(self, t: float, velocity: Array, flying: bool) -> Array:
        """Feed the velocity [m/s] measured at t [s] (commands sent `lag` [s] earlier act
        now); `flying`: the vehicle is in offboard on the station's setpoints (False resets).
        Returns d_hat."""
        if not flying or not self.settings.enabled:
            if self._v_hat is not None:
                self.reset("not flying its plan in offboard")
            return self.value
        v = (float(velocity[0]), float(velocity[1]), float(velocity[2]))
        if t <= self._t or not all(map(math.isfinite, v)):
            return self.value
        last, self._t = self._t, t
        if self._v_hat is None or t - last > MAX_GAP or not self._times:
            self._v_hat = v
            return self.value
        dt, lag = t - last, self.settings.lag
        pushed = self._integral(last - lag, t - lag)  # [m/s] what the commands did
        k1, k2 = min(1.0, self.l1 * dt), self.l2 * dt
        v_hat, d = [], []
        for axis in range(3):
            predicted = self._v_hat[axis] + pushed[axis] + self._d[axis] * dt
            innovation = v[axis] - predicted
            v_hat.append(predicted + k1 * innovation)
            bound = self._bound[axis]
            d.append(min(bound, max(-bound, self._d[axis] + k2 * innovation)))
        self._v_hat = (v_hat[0], v_hat[1], v_hat[2])
        self._d = (d[0], d[1], d[2])
        self.value = np.array(d)
        return self.value

    def _integral(self, start: float, end: float) -> tuple[float, float, float]:
        """The integral [m/s] of the commands (each held from its time on) over [start, end]."""
        times, commands = self._times, self._commands
        k = max(bisect.bisect_right(times, start) - 1, 0)  # the command in force at `start`
        x = y = z = 0.0
        lo, n = start, len(times)
        while lo < end and k < n:
            hi = min(times[k + 1] if k + 1 < n else end, end)
            if hi > lo:
                a, span = commands[k], hi - lo
                x, y, z = x + a[0] * span, y + a[1] * span, z + a[2] * span
                lo = hi
            k += 1
        return x, y, z
