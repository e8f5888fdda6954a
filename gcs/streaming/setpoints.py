"""Setpoints: the plan at time t plus feedback, as attitude + normalised thrust.

At time t [s] the plan gives the reference p_ref [m], v_ref [m/s], a_ref [m/s^2] (fleet frame,
x north, y east, z up). The commanded acceleration is

    a = clip(a_ref + Kp (p_ref - p) + Kd (v_ref - v), -max_acc, max_acc)     (per axis)

so that tracking errors do not eat the separation margin. It is turned into an attitude and a
specific thrust f [m/s^2] by the seed's eq. 15 (`flightmath.attitude.attitude_from_acceleration`),
and f into the autopilot's normalised thrust with the vehicle's hover thrust h (the normalised
thrust that holds altitude): thrust = clip(h * f / g, 0, 1).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from flightmath.attitude import GRAVITY, attitude_from_acceleration, normalised_thrust
from planner.protocol.plan import Plan

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class FeedbackGains:
    """Gains and limits of the tracking law.

    Attributes:
        kp: Position gain Kp in [1/s^2].
        kd: Velocity gain Kd in [1/s].
        max_acc: Per-axis bound on the commanded acceleration in [m/s^2].
        max_tilt: Largest roll or pitch sent to the vehicle in [rad].
    """

    kp: float = 4.0
    kd: float = 3.5
    max_acc: float = 4.0
    max_tilt: float = math.radians(35.0)


@dataclass(frozen=True)
class Setpoint:
    """One attitude + thrust setpoint and what it was made from.

    Attributes:
        t: Time of the setpoint in [s] (station clock).
        roll: [rad], PX4 body convention (positive right wing down).
        pitch: [rad] (positive nose up; negative pitch accelerates north at yaw 0).
        yaw: [rad], from north towards east.
        thrust: Normalised thrust in [0, 1].
        acceleration: Commanded acceleration in the fleet frame, shape (3,) [m/s^2].
        reference: Planned position p_ref at t in the fleet frame, shape (3,) [m].
    """

    t: float
    roll: float
    pitch: float
    yaw: float
    thrust: float
    acceleration: Array
    reference: Array


def tracking_acceleration(
    p_ref: Array, v_ref: Array, a_ref: Array, position: Array, velocity: Array, gains: FeedbackGains
) -> Array:
    """a = a_ref + Kp (p_ref - p) + Kd (v_ref - v), clipped per axis to gains.max_acc [m/s^2]."""
    a = a_ref + gains.kp * (p_ref - position) + gains.kd * (v_ref - velocity)
    return _clip(a, gains.max_acc)


def _clip(a: Array, bound: float) -> Array:
    """`a` clipped to [-bound, bound] per element: np.clip's own overhead is 3-5 us, and
    every vehicle's 50 Hz setpoint clips several 3-vectors (at 50 vehicles the setpoint tasks
    fill most of a core)."""
    return np.minimum(np.maximum(a, -bound), bound)


def setpoint_from_acceleration(
    t: float,
    acceleration: Array,
    reference: Array,
    hover_thrust: float,
    gains: FeedbackGains,
    yaw: float = 0.0,
) -> Setpoint:
    """Attitude + normalised thrust that produce `acceleration` [m/s^2] at `yaw` [rad]."""
    att = attitude_from_acceleration(acceleration, yaw)
    tilt = gains.max_tilt
    roll = min(tilt, max(-tilt, att.roll))
    pitch = min(tilt, max(-tilt, att.pitch))
    thrust = normalised_thrust(att.thrust, hover_thrust)
    return Setpoint(t, roll, pitch, yaw, thrust, np.asarray(acceleration, float), reference)


def compute_setpoint(
    plan: Plan | None,
    t: float,
    position: Array,
    velocity: Array,
    hover_thrust: float,
    gains: FeedbackGains,
    hold_position: Array | None = None,
    yaw: float = 0.0,
    bias: Array | None = None,
) -> Setpoint:
    """The setpoint at time t [s] for a vehicle at `position` [m] with `velocity` [m/s].

    Without a plan the vehicle holds `hold_position` (or where it is) at rest. `bias` [m/s^2]
    (`AccelerationBiasEstimator`) is taken off the commanded acceleration.
    """
    if plan is None:
        p_ref = np.asarray(position if hold_position is None else hold_position, float)
        v_ref = np.zeros(3)
        a_ref = np.zeros(3)
    else:
        p_ref, v_ref, a_ref = plan.sample(t)
    a = tracking_acceleration(p_ref, v_ref, a_ref, position, velocity, gains)
    if bias is not None:
        a = _clip(a - bias, gains.max_acc)
    return setpoint_from_acceleration(t, a, p_ref, hover_thrust, gains, yaw)


class HoverThrustEstimator:
    """Online estimate of the hover thrust from the observed acceleration.

    With a thrust linear in the normalised command u, the specific thrust is f = g u / h. The
    observed specific force is |a_obs + g e_z| (a_obs from successive velocities), so each sample
    gives h = g u / |a_obs + g e_z|; a first-order low-pass of time constant `tau` [s] smooths it.
    Commands are matched to observations `delay` [s] later (the vehicle's thrust lag).

    Args:
        initial: Configured hover thrust, the starting estimate.
        tau: Filter time constant in [s].
        bounds: The estimate is kept inside these normalised thrusts.
        delay: Lag in [s] between a command and the acceleration it produces.
    """

    def __init__(
        self,
        initial: float,
        tau: float = 2.0,
        bounds: tuple[float, float] = (0.1, 0.9),
        delay: float = 0.05,
    ) -> None:
        self.value = float(initial)
        self.tau = tau
        self.bounds = bounds
        self.delay = delay
        self._commands = _Commands()
        self._last: tuple[float, Array] | None = None

    def command(self, t: float, thrust: float) -> None:
        """Record the normalised thrust sent at time t [s]."""
        self._commands.add(t, thrust)

    def observe(self, t: float, velocity: Array) -> float:
        """Feed a velocity [m/s] (fleet frame) observed at t [s]; returns the estimate."""
        velocity = np.asarray(velocity, float)
        last, self._last = self._last, (t, velocity)
        if last is None:
            return self.value
        dt = t - last[0]
        if dt <= 1e-4 or dt > 0.5:
            return self.value
        u = self._commands.at(t - self.delay)
        if u is None:
            return self.value
        a_obs = (velocity - last[1]) / dt
        f = float(np.linalg.norm(a_obs + np.array([0.0, 0.0, GRAVITY])))
        if f < 0.3 * GRAVITY or u <= 0.02:
            return self.value
        h = GRAVITY * u / f
        alpha = min(1.0, dt / self.tau)
        self.value = float(np.clip(self.value + alpha * (h - self.value), *self.bounds))
        return self.value


class AccelerationBiasEstimator:
    """Online estimate of a slowly varying acceleration disturbance (a disturbance observer).

    A real autopilot does not produce exactly the commanded acceleration: its attitude estimate
    is off by a degree or two (0.2-0.3 m/s^2 sideways), and the planner, which starts every plan
    from the measured state, has little gain left near the goal to fight it (PX4 SITL vehicles
    sat 0.4 m from their goals for seconds). Each velocity sample gives the observed
    acceleration a_obs; the bias is b = a_obs - a_cmd (the command `delay` [s] earlier),
    low-passed with time constant `tau` [s] and bounded by `limit` [m/s^2] per axis, from the
    samples near hover only (horizontal command before compensation within `quiet` [m/s^2]:
    while manoeuvring the autopilot's lag and drag dominate and were read as a bias of
    0.8 m/s^2); the station then commands a - b. Fleet frame, horizontal only (the vertical
    axis is the hover thrust's, see `HoverThrustEstimator`).

    Args:
        tau: Filter time constant [s].
        limit: Largest bias estimated per axis [m/s^2].
        delay: Lag [s] between a command and the acceleration it produces.
        quiet: Largest horizontal command [m/s^2] of a sample that is used.
    """

    def __init__(
        self, tau: float = 5.0, limit: float = 0.5, delay: float = 0.1, quiet: float = 0.3
    ) -> None:
        self.value = np.zeros(3)
        self.tau = tau
        self.limit = limit
        self.delay = delay
        self.quiet = quiet
        self._commands = _Commands()
        self._last: tuple[float, Array] | None = None

    def command(self, t: float, acceleration: Array) -> None:
        """Record the acceleration [m/s^2] commanded (bias compensation included) at t [s]."""
        self._commands.add(t, np.asarray(acceleration, float))

    def observe(self, t: float, velocity: Array) -> Array:
        """Feed a velocity [m/s] observed at t [s]; returns the bias estimate [m/s^2]."""
        velocity = np.asarray(velocity, float)
        last, self._last = self._last, (t, velocity)
        if last is None or not np.all(np.isfinite(velocity)):
            return self.value
        dt = t - last[0]
        if dt <= 1e-4 or dt > 0.5:
            return self.value
        commanded = self._commands.at(t - self.delay)
        if commanded is None:
            return self.value
        # manoeuvring (lag and drag, not the bias, dominate) is told by the command before the
        # compensation: gated on the compensated one, no bias beyond `quiet` could be learnt
        # (PX4 SITL vehicles sat 0.2-0.3 m off their goals with the estimate stuck at 0.15)
        b = self.value
        if max(abs(commanded[0] + b[0]), abs(commanded[1] + b[1])) > self.quiet:
            return self.value
        a_obs = (velocity - last[1]) / dt
        sample = a_obs - commanded
        sample[2] = 0.0
        alpha = min(1.0, dt / self.tau)
        self.value = _clip(self.value + alpha * (sample - self.value), self.limit)
        return self.value


class _Commands:
    """The last commands sent, by time: `at(t)` is the last one sent at or before t [s]
    (found by bisection: a scan of the 100-200 kept cost 20 us a setpoint)."""

    KEEP = 200

    def __init__(self) -> None:
        self._times: list[float] = []
        self._values: list[Any] = []

    def add(self, t: float, value: Any) -> None:
        self._times.append(t)
        self._values.append(value)
        if len(self._times) > self.KEEP:
            del self._times[: self.KEEP // 2], self._values[: self.KEEP // 2]

    def at(self, t: float) -> Any:
        k = bisect.bisect_right(self._times, t)
        return self._values[k - 1] if k else None
