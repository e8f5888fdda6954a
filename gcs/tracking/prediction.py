"""The vehicle's state predicted to when the next setpoint acts: its response lag taken out of
the feedback loop (a Smith predictor).

A vehicle that flies its attitude + thrust setpoints with a lag L (its attitude and thrust
loops) accelerates, from t to t + L, as the setpoints sent from t - L to t say: those are
already sent, so where it will be at t + L, when the setpoint made now starts to act, is known
at t from its measured state and them. The feedback on that predicted state against the plan
at t + L is a feedback without the lag; on the measured state, the lag is in the loop and
costs it phase. PX4 SIH follows its attitude setpoints about 0.2 s late (measured in its
log: the estimated attitude fits the setpoint 0.2 s earlier best, 0.8 of it); the tracking
law's Kp = 4, Kd = 3.5 cross over at 3.7 rad/s, where 0.2 s and the telemetry's age take
45-50 of its 73 degrees of phase margin: what is left rings, and the vehicle was 0.1 m off
its plan most of the time, never settling at its goal in its estimate.

The model is the disturbance observer's (gcs.tracking.disturbance): a(s) = a_sent(s - L) + d,
each command held from its time on, d the observer's estimate. The state measured at `start`
(the telemetry's sample) is carried to `end` (now + L) exactly for those piecewise-constant
accelerations; the telemetry's age is predicted over along with the lag.
"""

from __future__ import annotations

import bisect

import numpy as np
import numpy.typing as npt

from gcs.tracking.commands import CommandHistory

Array = npt.NDArray[np.float64]


class Predictor:
    """One vehicle's recent commands and its state predicted from them.

    Args:
        lag: L [s], the vehicle's response lag: a command sent at t acts from t + L; one for
            all axes, or (north, east, up): PX4 SIH's thrust acts about 0.04 s late, its
            attitude (the horizontal axes) 0.2 s.
        sent: The commands to replay, when their owner keeps them (the disturbance observer
            on positions); default: its own, fed by `command`.
    """

    def __init__(self, lag: float | tuple[float, float, float],
                 sent: CommandHistory | None = None) -> None:
        self.lags = (lag, lag, lag) if isinstance(lag, (int, float)) else tuple(lag)
        self._sent = CommandHistory() if sent is None else sent

    @property
    def lag(self) -> float:
        """[s] The longest of the axes' lags."""
        return max(self.lags)

    def reset(self) -> None:
        """Forget the commands (the vehicle flies another mode's)."""
        self._sent.clear()

    def command(self, t: float, acceleration: Array) -> None:
        """The acceleration [m/s^2] the setpoint sent at t [s] stands for."""
        self._sent.add(t, acceleration)

    def predict(
        self, position: Array, velocity: Array, start: float, end: float, disturbance: Array | None
    ) -> tuple[Array, Array]:
        """The position [m] and velocity [m/s] at `end` [s] of a vehicle measured at them at
        `start` [s]: accelerated from then on, per axis, by the commands sent that axis's lag
        earlier plus `disturbance` [m/s^2] (None: zero). Before any command, at the
        measured velocity."""
        p = [float(position[0]), float(position[1]), float(position[2])]
        v = [float(velocity[0]), float(velocity[1]), float(velocity[2])]
        d = (0.0, 0.0, 0.0) if disturbance is None else tuple(float(x) for x in disturbance)
        times, commands = self._sent.times, self._sent.commands
        n = len(times)
        for axis in range(3):
            lag = self.lags[axis]
            k = bisect.bisect_right(times, start - lag) - 1  # the command in force at `start`
            lo, x, u = start, p[axis], v[axis]
            while lo < end:
                hi = end if k + 1 >= n else min(times[k + 1] + lag, end)
                span = hi - lo
                if span > 0.0:
                    a = commands[k][axis] + d[axis] if k >= 0 else 0.0
                    x += u * span + 0.5 * a * span * span
                    u += a * span
                    lo = hi
                k += 1
            p[axis], v[axis] = x, u
        return np.array(p), np.array(v)
