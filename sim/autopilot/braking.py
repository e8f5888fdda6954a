"""How PX4's Hold brakes, for the simulator's HOLD: a stop point and a jerk-limited way there.

PX4 (navigator `Loiter::set_loiter_position` -> `calculate_breaking_stop`) puts a multicopter's
hold point where it can stop, not where it is: along the horizontal velocity v, at the distance
`computeBrakingDistanceFromVelocity(v, MPC_JERK_AUTO, MPC_ACC_HOR, 0.6 MPC_JERK_AUTO)`

    d(v) = v (v / (2 MPC_ACC_HOR) + 0.6)                                           [m]

and at the altitude of the switch. Its position smoothing then flies a jerk-limited
trajectory there (`PositionSmoothing`: the speed towards the target capped by
`computeMaxSpeedFromDistance`, the velocity tracked with jerk MPC_JERK_AUTO and acceleration
MPC_ACC_HOR horizontally, MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX vertically), from the vehicle's
state at the switch; the position controller tracks it. `HoldTrajectory` is that reference
(horizontal as one 2-D vector, vertical on its own), stepped at the controller's rate; the
firmware's position controller tracks it with feed-forward, as PX4's does. Before this the
simulator's HOLD was a position step 0.4 s ahead, which stopped shorter than PX4 does and
flew its own overshoot.

All in NED [m], [m/s], [m/s^2], [m/s^3].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]

DELAY_ACCELERATION = 0.6
"""PX4's `accel_delay_max / jerk` in calculate_breaking_stop: 0.6 s of travel at the initial
speed are added to the stopping distance (the time to turn a full acceleration round)."""


@dataclass(frozen=True)
class HoldLimits:
    """The PX4 parameters its Hold brakes with (PX4's defaults).

    Attributes:
        acc_hor: MPC_ACC_HOR [m/s^2].
        jerk: MPC_JERK_AUTO [m/s^3].
        acc_up: MPC_ACC_UP_MAX [m/s^2].
        acc_down: MPC_ACC_DOWN_MAX [m/s^2].
        speed_hor: MPC_XY_CRUISE [m/s], the fastest it flies back to the hold point.
        speed_up, speed_down: MPC_Z_V_AUTO_UP / _DN [m/s].
    """

    acc_hor: float = 3.0
    jerk: float = 4.0
    acc_up: float = 4.0
    acc_down: float = 3.0
    speed_hor: float = 5.0
    speed_up: float = 3.0
    speed_down: float = 1.5


def braking_distance(speed: float, limits: HoldLimits) -> float:
    """[m] PX4's stopping distance from a horizontal `speed` [m/s] (d(v) above)."""
    return speed * (speed / (2.0 * limits.acc_hor) + DELAY_ACCELERATION)


def stop_point(position: Vec3, velocity: Vec3, limits: HoldLimits) -> Vec3:
    """Where PX4's Hold holds: d(v) ahead along the horizontal velocity, at this altitude."""
    vx, vy = velocity[0], velocity[1]
    speed = math.hypot(vx, vy)
    if speed < 1e-6:
        return position
    d = braking_distance(speed, limits) / speed
    return (position[0] + vx * d, position[1] + vy * d, position[2])


def max_speed_from_distance(jerk: float, acc: float, distance: float) -> float:
    """[m/s] PX4's `computeMaxSpeedFromDistance(jerk, acc, distance, 0)`: the fastest speed
    from which it stops within `distance` [m] (constant deceleration after a 2 acc / jerk
    delay)."""
    b = 4.0 * acc * acc / jerk
    c = -2.0 * acc * distance
    return 0.5 * (-b + math.sqrt(b * b - 4.0 * c))


class _Axis:
    """A jerk-limited reference (position, velocity, acceleration) in 1 or 2 dimensions."""

    def __init__(self, p: list[float], v: list[float], a: list[float]) -> None:
        self.p, self.v, self.a = p, v, a

    def step(self, target: list[float], dt: float, jerk: float, acc: float, speed: float
             ) -> None:
        """One step of `dt` [s] towards `target`: the speed towards it capped by `speed` and
        by what stops there, the velocity tracked within the acceleration bound `acc` and
        `jerk`."""
        err = [t - p for t, p in zip(target, self.p)]
        dist = math.sqrt(sum(e * e for e in err))
        cap = min(speed, max_speed_from_distance(jerk, acc, dist)) if dist > 1e-9 else 0.0
        v_sp = [e / dist * cap for e in err] if dist > 1e-9 else [0.0] * len(err)
        dv = [s - v for s, v in zip(v_sp, self.v)]
        dv_norm = math.sqrt(sum(d * d for d in dv))
        # the acceleration from which the jerk limit just brings the velocity error to zero
        a_mag = min(acc, math.sqrt(2.0 * jerk * dv_norm))
        a_des = [d / dv_norm * a_mag for d in dv] if dv_norm > 1e-9 else [0.0] * len(dv)
        da = [d - a for d, a in zip(a_des, self.a)]
        da_norm = math.sqrt(sum(d * d for d in da))
        limit = jerk * dt
        if da_norm > limit:
            da = [d * limit / da_norm for d in da]
        a_new = [a + d for a, d in zip(self.a, da)]
        self.p = [p + v * dt + 0.5 * a * dt * dt for p, v, a in zip(self.p, self.v, a_new)]
        self.v = [v + a * dt for v, a in zip(self.v, a_new)]
        self.a = a_new


class HoldTrajectory:
    """PX4 Hold's reference from the vehicle's state at the switch to its stop point.

    Args:
        position, velocity, acceleration: The vehicle's state at the switch (NED).
        limits: The braking limits.
    """

    def __init__(self, position: Vec3, velocity: Vec3, acceleration: Vec3,
                 limits: HoldLimits) -> None:
        self.limits = limits
        self.target = stop_point(position, velocity, limits)
        self._xy = _Axis([position[0], position[1]], [velocity[0], velocity[1]],
                         [acceleration[0], acceleration[1]])
        self._z = _Axis([position[2]], [velocity[2]], [acceleration[2]])

    def step(self, dt: float) -> tuple[Vec3, Vec3, Vec3]:
        """Advance `dt` [s]; the reference position, velocity and acceleration (NED)."""
        lim = self.limits
        self._xy.step([self.target[0], self.target[1]], dt, lim.jerk, lim.acc_hor,
                      lim.speed_hor)
        down = self.target[2] > self._z.p[0]  # NED: the target is below
        self._z.step([self.target[2]], dt, lim.jerk, lim.acc_down if down else lim.acc_up,
                     lim.speed_down if down else lim.speed_up)
        p = (self._xy.p[0], self._xy.p[1], self._z.p[0])
        v = (self._xy.v[0], self._xy.v[1], self._z.v[0])
        a = (self._xy.a[0], self._xy.a[1], self._z.a[0])
        return p, v, a
