"""The vehicle's own position controller, flown in HOLD, POSCTL, TAKEOFF, LAND and failsafe.

A cascade like PX4's multicopter position control: position error -> velocity setpoint
(P, limited speed) -> acceleration setpoint (P on velocity error plus feed-forward, limited
tilt) -> attitude and normalised thrust (:mod:`flightmath.attitude`, the same conversion the
station uses). All vectors in NED [m], [m/s], [m/s^2].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightmath.attitude import GRAVITY, normalised_thrust, tilt_and_thrust
from sim.physics import AttitudeCommand

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class ControllerGains:
    """Gains and limits of the position cascade.

    Attributes:
        kp_xy, kp_z: Position gains in [1/s].
        kv_xy, kv_z: Velocity gains in [1/s].
        max_speed_xy: Horizontal speed limit in [m/s].
        max_climb, max_descent: Vertical speed limits in [m/s].
        max_accel_z: Vertical acceleration limit in [m/s^2].
        tilt_margin: Fraction of the vehicle's max tilt the controller may use.
    """

    kp_xy: float = 1.0
    kp_z: float = 1.2
    kv_xy: float = 2.5
    kv_z: float = 3.0
    max_speed_xy: float = 5.0
    max_climb: float = 1.5
    max_descent: float = 1.0
    max_accel_z: float = 4.0
    tilt_margin: float = 0.9


def _limit_norm2(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    if n <= limit or n == 0.0:
        return x, y
    return x * limit / n, y * limit / n


class PositionController:
    """Tracks a position (or a velocity) with feed-forward, returning attitude commands.

    Args:
        hover_thrust: Normalised hover thrust of the vehicle.
        max_tilt: Vehicle tilt limit in [rad].
        gains: Cascade gains and limits.
    """

    def __init__(
        self, hover_thrust: float, max_tilt: float, gains: ControllerGains | None = None
    ) -> None:
        self.gains = gains if gains is not None else ControllerGains()
        self.configure(hover_thrust, max_tilt)

    def configure(self, hover_thrust: float, max_tilt: float) -> None:
        """Take new vehicle parameters (PARAM_SET)."""
        self.hover_thrust = hover_thrust
        self.max_accel_xy = GRAVITY * math.tan(max_tilt * self.gains.tilt_margin)

    def update(
        self,
        position: Vec3,
        velocity: Vec3,
        yaw: float,
        *,
        target_position: Vec3 | None,
        target_velocity: Vec3 = (0.0, 0.0, 0.0),
        target_acceleration: Vec3 = (0.0, 0.0, 0.0),
    ) -> AttitudeCommand:
        """Attitude and thrust command for one control step.

        Args:
            position, velocity: Current state in NED.
            yaw: Heading to hold in [rad].
            target_position: Position to hold, or None to track ``target_velocity`` only.
            target_velocity: Velocity feed-forward (or setpoint without a position).
            target_acceleration: Acceleration feed-forward.
        """
        g = self.gains
        vx_sp, vy_sp, vz_sp = target_velocity
        if target_position is not None:
            vx_sp += g.kp_xy * (target_position[0] - position[0])
            vy_sp += g.kp_xy * (target_position[1] - position[1])
            vz_sp += g.kp_z * (target_position[2] - position[2])
        vx_sp, vy_sp = _limit_norm2(vx_sp, vy_sp, g.max_speed_xy)
        vz_sp = min(g.max_descent, max(-g.max_climb, vz_sp))
        ax = g.kv_xy * (vx_sp - velocity[0]) + target_acceleration[0]
        ay = g.kv_xy * (vy_sp - velocity[1]) + target_acceleration[1]
        az = g.kv_z * (vz_sp - velocity[2]) + target_acceleration[2]
        ax, ay = _limit_norm2(ax, ay, self.max_accel_xy)
        az = min(g.max_accel_z, max(-g.max_accel_z, az))
        roll, pitch, specific = tilt_and_thrust(ax, ay, -az, yaw)  # NED -> z up
        return AttitudeCommand(roll, pitch, yaw, normalised_thrust(specific, self.hover_thrust))
