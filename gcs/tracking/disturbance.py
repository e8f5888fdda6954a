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

from gcs.tracking.commands import CommandHistory
from gcs.tracking.prediction import Predictor

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

MAX_GAP = 0.5
"""[s] After a longer silence the observer starts again from the velocity (keeping d_hat)."""
POSITION_BANDWIDTHS = (4.0, 6.0)
"""[rad/s] `bandwidth` and `velocity_bandwidth` with `from_positions` (PX4 SIH under `serve`:
1.5 / 5 left the vehicle 0.12 m from its goal, 3 / 5 and 4 / 6 0.06 m, 4 / 6 with the fewest
setpoints beyond the tracking margin; docs/tracking.md)."""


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
        from_positions: Observe the positions instead of the reported velocities, with the
            velocity as a state of the model too (`velocity`, the one to feed back): for
            vehicles whose reported velocity is worse than their positions' rate.
        velocity_bandwidth: omega_v [rad/s], with `from_positions`: the position and
            velocity estimates' double pole (the disturbance's stays at `bandwidth`).
        lag_vertical: [s] With `from_positions`, the vertical axis's lag (None: `lag`).
    """

    enabled: bool = True
    bandwidth: float = 1.5
    limit: tuple[float, float] = (2.0, 3.0)
    lag: float = 0.06
    from_positions: bool = False
    velocity_bandwidth: float = 5.0
    lag_vertical: float | None = None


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
        wv, wd = settings.velocity_bandwidth, settings.bandwidth  # (s + wv)^2 (s + wd)
        self._position_gains = (2.0 * wv + wd, wv * wv + 2.0 * wv * wd, wv * wv * wd)
        z = settings.lag if settings.lag_vertical is None else settings.lag_vertical
        lags = (settings.lag, settings.lag, z)
        self._sent = CommandHistory()
        # on positions, the model's prediction replays the same commands (one copy of them)
        self._predictor = Predictor(lags, self._sent) if settings.from_positions else None
        self._p_hat: Array | None = None
        self.velocity = np.full(3, np.nan)
        """[m/s] With `from_positions`: the velocity estimate at the last position observed."""
        h, z = settings.limit
        self._bound = (h, h, z)
        # plain floats: numpy's per-operation overhead on 3-vectors made it 35 us a setpoint
        # (50 vehicles at 50 Hz: 9 % of a core of the streamer's), 3-vectors as tuples
        self._d = (0.0, 0.0, 0.0)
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
        self._p_hat = None
        self.velocity = np.full(3, np.nan)
        self._sent.clear()  # (the prediction's too)

    def command(self, t: float, acceleration: Array) -> None:
        """The acceleration [m/s^2] the setpoint sent at t [s] stands for."""
        self._sent.add(t, acceleration)

    def observe_position(self, t: float, position: Array, velocity: Array, flying: bool) -> Array:
        """With `from_positions`: feed the position [m] measured at t [s] (`observe`'s
        counterpart: the model carries position and velocity, the innovation is the
        position's; the reported `velocity` [m/s] only starts it). Returns d_hat;
        `velocity` is then the velocity estimate at t."""
        if not flying or not self.settings.enabled or self._predictor is None:
            if self._v_hat is not None:
                self.reset("not flying its plan in offboard")
            return self.value
        p = np.asarray(position, float)
        if t <= self._t or not np.isfinite(p).all():
            return self.value
        last, self._t = self._t, t
        if self._p_hat is None or self._v_hat is None or t - last > MAX_GAP or not self._sent.times:
            v0 = np.asarray(velocity, float)
            v0 = v0 if np.isfinite(v0).all() else np.zeros(3)
            self._v_hat = (float(v0[0]), float(v0[1]), float(v0[2]))
            self._p_hat = p
            self.velocity = v0
            return self.value
        dt = t - last
        p_pred, v_pred = self._predictor.predict(self._p_hat, np.array(self._v_hat), last, t,
                                               np.array(self._d))
        e = p - p_pred
        l1, l2, l3 = self._position_gains
        self._p_hat = p_pred + min(1.0, l1 * dt) * e
        v = v_pred + l2 * dt * e
        self._v_hat = (float(v[0]), float(v[1]), float(v[2]))
        d = []
        for axis in range(3):
            bound = self._bound[axis]
            d.append(min(bound, max(-bound, self._d[axis] + l3 * dt * float(e[axis]))))
        self._d = (d[0], d[1], d[2])
        self.value = np.array(d)
        self.velocity = v
        return self.value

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
        if self._v_hat is None or t - last > MAX_GAP or not self._sent.times:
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
        times, commands = self._sent.times, self._sent.commands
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
