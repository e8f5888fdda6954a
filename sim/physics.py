"""Physics of one lightweight quadrotor: translation in NED with attitude and thrust lags.

Model (all in the vehicle's local NED frame, z down, ground at z = 0):

    thrust force  F = thrust_gain * thrust / hover_thrust * mass * g       along body -z
    acceleration  a = -F/mass * b_z + [0, 0, g] - drag/mass * (v - wind - gust) + force/mass

where ``b_z`` is the body z axis in NED from the ZYX Euler angles. Roll, pitch and yaw follow
their commands with first-order lags of time constant ``attitude_tau`` (the commanded tilt is
limited to ``max_tilt``); the thrust follows its command with time constant ``thrust_tau``.
Gusts are a seeded first-order Gauss-Markov process; `thrust_gain` and the constant `force`
(`force_ned`) are disturbances no controller is told of. The state is integrated with
semi-implicit Euler at a fixed step. Plain floats keep one step cheap for 50-vehicle fleets.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from flightmath.attitude import GRAVITY
from flightmath.quaternion import wrap_pi
from sim.params import VehicleParams


@dataclass(frozen=True)
class AttitudeCommand:
    """What the attitude and thrust loops track.

    Attributes:
        roll, pitch, yaw: Commanded ZYX Euler angles in [rad] (body -> NED).
        thrust: Commanded normalised thrust in [0, 1].
        body_rates: If not None, (p, q, r) body rates in [rad/s] that move the commanded
            attitude instead of holding it.
    """

    roll: float
    pitch: float
    yaw: float
    thrust: float
    body_rates: tuple[float, float, float] | None = None


def limit_tilt(roll: float, pitch: float, max_tilt: float) -> tuple[float, float]:
    """Roll and pitch in [rad] with the tilt ``acos(cos roll cos pitch)`` limited to max_tilt.

    The body z axis keeps its direction of tilt and is brought onto the max_tilt cone.
    """
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    bx, by, bz = sp * cr, -sr, cp * cr  # body z axis in the heading frame
    if bz >= math.cos(max_tilt):
        return roll, pitch
    h = math.hypot(bx, by)
    if h == 0.0:  # upside down along the vertical: no direction of tilt, level it
        return 0.0, 0.0
    s, c = math.sin(max_tilt), math.cos(max_tilt)
    bx, by = bx / h * s, by / h * s
    return -math.asin(by), math.atan2(bx, c)


class Quadrotor:
    """State and fixed-step integration of one vehicle.

    Attributes (NED, SI units): ``x, y, z`` [m], ``vx, vy, vz`` [m/s], ``ax, ay, az`` [m/s^2]
    (last step), ``roll, pitch, yaw`` [rad], ``roll_rate, pitch_rate, yaw_rate`` [rad/s]
    (Euler angle rates), ``thrust`` (normalised, actual), ``motors_on`` (armed),
    ``on_ground``.
    """

    def __init__(
        self,
        params: VehicleParams,
        position_ned: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw: float = 0.0,
        *,
        airborne: bool = True,
        rng: random.Random | None = None,
    ) -> None:
        self.rng = rng if rng is not None else random.Random(params.seed)
        self.x, self.y, self.z = (float(c) for c in position_ned)
        self.vx = self.vy = self.vz = 0.0
        self.ax = self.ay = self.az = 0.0
        self.roll = self.pitch = 0.0
        self.yaw = wrap_pi(float(yaw))
        self.roll_rate = self.pitch_rate = self.yaw_rate = 0.0
        self.gust = [0.0, 0.0, 0.0]
        self.motors_on = airborne
        self.on_ground = not airborne
        self.set_params(params)
        self.thrust = params.hover_thrust if airborne else 0.0
        self.command = AttitudeCommand(0.0, 0.0, self.yaw, self.thrust)

    def set_params(self, params: VehicleParams) -> None:
        """Take new parameters (from PARAM_SET) without touching the state."""
        self.params = params
        self.dt = 1.0 / params.physics_rate_hz
        self._k_att = 1.0 - math.exp(-self.dt / params.attitude_tau)
        self._k_thr = 1.0 - math.exp(-self.dt / params.thrust_tau)
        # [m/s^2] per unit thrust
        self._force_per_thrust = params.thrust_gain * GRAVITY / params.hover_thrust
        self._push = tuple(f / params.mass for f in params.force_ned)  # [m/s^2]
        self._drag_per_mass = params.drag / params.mass
        self._gust_decay = math.exp(-self.dt / params.gust_tau)
        self._gust_kick = params.gust_std * math.sqrt(1.0 - self._gust_decay**2)

    def set_command(self, command: AttitudeCommand) -> None:
        """Track a new attitude and thrust; the tilt is limited to ``max_tilt``."""
        roll, pitch = limit_tilt(command.roll, command.pitch, self.params.max_tilt)
        thrust = min(1.0, max(0.0, command.thrust))
        self.command = AttitudeCommand(roll, pitch, command.yaw, thrust, command.body_rates)

    def step(self) -> None:
        """Advance the state by one fixed step ``dt``."""
        dt = self.dt
        cmd = self.command
        if cmd.body_rates is not None:
            cmd = self._integrate_rates(cmd, dt)
        roll0, pitch0, yaw0 = self.roll, self.pitch, self.yaw
        k = self._k_att
        self.roll += (cmd.roll - self.roll) * k
        self.pitch += (cmd.pitch - self.pitch) * k
        self.yaw = wrap_pi(self.yaw + wrap_pi(cmd.yaw - self.yaw) * k)
        self.roll_rate = (self.roll - roll0) / dt
        self.pitch_rate = (self.pitch - pitch0) / dt
        self.yaw_rate = wrap_pi(self.yaw - yaw0) / dt
        target_thrust = cmd.thrust if self.motors_on else 0.0
        self.thrust += (target_thrust - self.thrust) * self._k_thr

        cr, sr = math.cos(self.roll), math.sin(self.roll)
        cp, sp = math.cos(self.pitch), math.sin(self.pitch)
        cy, sy = math.cos(self.yaw), math.sin(self.yaw)
        bzx = cy * sp * cr + sy * sr
        bzy = sy * sp * cr - cy * sr
        bzz = cp * cr
        f = self.thrust * self._force_per_thrust

        p = self.params
        if self._gust_kick > 0.0:
            g = self.gust
            for i in range(3):
                g[i] = g[i] * self._gust_decay + self._gust_kick * self.rng.gauss(0.0, 1.0)
        kd = self._drag_per_mass
        wx = p.wind_ned[0] + self.gust[0]
        wy = p.wind_ned[1] + self.gust[1]
        wz = p.wind_ned[2] + self.gust[2]
        push = self._push
        ax = -f * bzx - kd * (self.vx - wx) + push[0]
        ay = -f * bzy - kd * (self.vy - wy) + push[1]
        az = -f * bzz + GRAVITY - kd * (self.vz - wz) + push[2]

        if self.on_ground and az >= 0.0:
            # Resting on the ground: the ground carries the weight and friction holds it.
            self.vx = self.vy = self.vz = 0.0
            self.ax = self.ay = self.az = 0.0
            self.z = 0.0
            return
        self.on_ground = False
        self.vx += ax * dt
        self.vy += ay * dt
        self.vz += az * dt
        self.x += self.vx * dt
        self.y += self.vy * dt
        self.z += self.vz * dt
        self.ax, self.ay, self.az = ax, ay, az
        if self.z >= 0.0:
            # Touch down: stop on the ground.
            self.z = 0.0
            self.vx = self.vy = self.vz = 0.0
            self.on_ground = True

    def _integrate_rates(self, cmd: AttitudeCommand, dt: float) -> AttitudeCommand:
        """Move the commanded attitude by the commanded body rates (Euler kinematics)."""
        assert cmd.body_rates is not None
        p, q, r = cmd.body_rates
        phi, theta = cmd.roll, cmd.pitch
        c_theta = max(1e-3, math.cos(theta))
        roll_dot = p + (q * math.sin(phi) + r * math.cos(phi)) * math.tan(theta)
        pitch_dot = q * math.cos(phi) - r * math.sin(phi)
        yaw_dot = (q * math.sin(phi) + r * math.cos(phi)) / c_theta
        roll, pitch = limit_tilt(phi + roll_dot * dt, theta + pitch_dot * dt, self.params.max_tilt)
        self.command = AttitudeCommand(
            roll, pitch, wrap_pi(cmd.yaw + yaw_dot * dt), cmd.thrust, cmd.body_rates
        )
        return self.command
