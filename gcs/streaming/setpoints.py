"""Setpoints: the plan at time t plus feedback, as attitude + normalised thrust.

At time t [s] the plan gives the reference p_ref [m], v_ref [m/s], a_ref [m/s^2] (fleet frame,
x north, y east, z up). The commanded acceleration is

    a = clip(a_ref + Kp (p_ref - p) + Kd (v_ref - v), -max_acc, max_acc)     (per axis)

so that tracking errors do not eat the separation margin. It is turned into an attitude and a
specific thrust f [m/s^2] by the seed's eq. 15 (`flightmath.attitude.attitude_from_acceleration`),
and f into the autopilot's normalised thrust with the vehicle's hover thrust h (the normalised
thrust that holds altitude): thrust = clip(h * f / g, 0, 1).

A constant disturbance d (a hover thrust a few percent off, an attitude estimate bias, a
steady push) would leave a constant error d / Kp: its estimate d_hat (gcs.tracking.disturbance)
is taken off, a = clip(a_ref + Kp (p_ref - p) + Kd (v_ref - v) - d_hat).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from flightmath.attitude import (
    GRAVITY,
    Attitude,
    acceleration_from_attitude,
    attitude_from_acceleration,
    normalised_thrust,
)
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
        lead: [s] The plan's acceleration is commanded this much early: the vehicle's
            response lag (its attitude and thrust loops, the link). The plans' accelerations
            step at every planner step; a vehicle that follows its command with a lag L flies
            each step L late, and the velocity lost, about L times the step, is a position
            error that only the feedback removes. For a first-order lag of time constant L,
            commanded L early, that velocity loss is zero.
    """

    kp: float = 4.0
    kd: float = 3.5
    max_acc: float = 4.0
    max_tilt: float = math.radians(35.0)
    lead: float = 0.0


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

    def produces(self, hover_thrust: float) -> Array:
        """The acceleration [m/s^2] (fleet frame) this attitude and thrust make on a vehicle
        of hover thrust `hover_thrust`: `acceleration` after the tilt and thrust clips (what
        the disturbance observer is told was sent, so that a clipped command winds nothing
        up)."""
        f = self.thrust * GRAVITY / hover_thrust
        return acceleration_from_attitude(Attitude(self.roll, self.pitch, self.yaw, f))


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
    disturbance: Array | None = None,
    sampled: float | None = None,
    ahead: Plan | None = None,
) -> Setpoint:
    """The setpoint at time t [s] for a vehicle at `position` [m] with `velocity` [m/s].

    Without a plan the vehicle holds `hold_position` (or where it is) at rest. `disturbance`
    [m/s^2] (the estimate d_hat of gcs.tracking.disturbance) is taken off the commanded
    acceleration, before its clip: offset-free tracking. `sampled` [s]: when the state was
    measured (default t): the feedback compares it with the plan at that instant (a state
    20 ms old against the plan of now reads 4 cm of error at 2 m/s that is not there), the
    plan's acceleration is taken at t + gains.lead, from `ahead` (the plan flown then, if
    another is staged to take over by then) or `plan`.
    """
    if plan is None:
        p_ref = np.asarray(position if hold_position is None else hold_position, float)
        v_ref = np.zeros(3)
        a_ref = np.zeros(3)
    elif (sampled is None or sampled >= t) and gains.lead <= 0.0:
        p_ref, v_ref, a_ref = plan.sample(t)
    else:
        p_ref, v_ref, _ = plan.sample(t if sampled is None or sampled >= t else sampled)
        a_ref = (plan if ahead is None else ahead).sample(t + gains.lead)[2]
    if disturbance is None:
        a = tracking_acceleration(p_ref, v_ref, a_ref, position, velocity, gains)
    else:
        a = a_ref + gains.kp * (p_ref - position) + gains.kd * (v_ref - velocity)
        a = _clip(a - disturbance, gains.max_acc)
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
        self.adopted = math.nan
        """The vehicle's own estimate last taken (`adopt`)."""
        self.tau = tau
        self.bounds = bounds
        self.delay = delay
        self._commands = _Commands()
        self._last: tuple[float, Array] | None = None

    def adopt(self, own: float) -> None:
        """Take the vehicle's own hover-thrust estimate `own` (normalised) as the estimate, once
        per value it reports (it learns its own in flight: ArduCopter's MOT_THST_HOVER)."""
        if own != self.adopted:
            self.adopted = own
            self.value = float(np.clip(own, *self.bounds))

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
