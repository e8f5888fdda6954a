"""Offboard setpoint messages read into :class:`sim.autopilot.firmware.Setpoint`, as PX4 reads them.

SET_ATTITUDE_TARGET (#82) gives an attitude quaternion and/or body rates plus a normalised
thrust; SET_POSITION_TARGET_LOCAL_NED (#84) gives NED position, velocity and/or acceleration
targets (velocity and acceleration also in BODY_NED, rotated by the current yaw) and a yaw. A
message that cannot be flown raises :class:`sim.autopilot.rejections.MessageRejected`; PX4 answers
neither kind, so neither do we.
"""

from __future__ import annotations

import math
from typing import Any

from flightmath.quaternion import euler_from_quaternion, is_unit_quaternion, wrap_pi
from sim.autopilot.firmware import Setpoint
from sim.autopilot.rejections import MessageRejected
from sim.link import mavlink as M
from sim.physics import AttitudeCommand

Vec3 = tuple[float, float, float]

RATE_IGNORE_BITS = (
    M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
    M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
    M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
)


def setpoint_from_attitude_target(
    msg: Any, now: float, tracked: AttitudeCommand, previous_thrust: float
) -> Setpoint:
    """The setpoint a SET_ATTITUDE_TARGET asks for.

    Args:
        msg: The decoded message.
        now: Simulated time [s] it arrived.
        tracked: The attitude being tracked now; rates without an attitude move it.
        previous_thrust: Normalised thrust kept when the message ignores the thrust.
    """
    mask = int(msg.type_mask)
    use_attitude = not mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    use_thrust = not mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
    rate_used = [not mask & bit for bit in RATE_IGNORE_BITS]
    use_rates = any(rate_used)
    if not use_attitude and not use_rates:
        raise MessageRejected(f"type_mask {mask:#x} ignores both attitude and rates")
    q = [float(c) for c in msg.q]
    if use_attitude and not is_unit_quaternion(q):
        raise MessageRejected(f"quaternion {q} is not a finite unit quaternion")
    if use_rates and not all(math.isfinite(r) for r, u in zip(rates, rate_used) if u):
        raise MessageRejected(f"body rates {rates} are not finite")
    thrust = float(msg.thrust)
    if use_thrust and not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
        raise MessageRejected(f"thrust {thrust} outside [0, 1]")
    if use_attitude:
        roll, pitch, yaw = euler_from_quaternion(q)
    else:  # rates move the attitude being tracked now
        roll, pitch, yaw = tracked.roll, tracked.pitch, tracked.yaw
    if not use_thrust:
        thrust = previous_thrust
    body_rates = None
    if use_rates and not use_attitude:  # with an attitude, PX4 takes rates as feed-forward only
        r = [float(v) if u else 0.0 for v, u in zip(rates, rate_used)]
        body_rates = (r[0], r[1], r[2])
    return Setpoint(time=now, attitude=AttitudeCommand(roll, pitch, yaw, thrust, body_rates))


def setpoint_from_position_target(msg: Any, now: float, yaw: float) -> Setpoint:
    """The setpoint a SET_POSITION_TARGET_LOCAL_NED asks for.

    Args:
        msg: The decoded message.
        now: Simulated time [s] it arrived.
        yaw: Current heading [rad], to rotate BODY_NED vectors into NED.
    """
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
        raise MessageRejected(f"coordinate_frame {frame} is not LOCAL_NED or BODY_NED")
    pos_used = not mask & 0b111
    vel_used = not mask & 0b111000
    acc_used = not mask & 0b111000000
    yaw_used = not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    if not (pos_used or vel_used or acc_used):
        raise MessageRejected(f"type_mask {mask:#x} ignores position, velocity and accel")
    if acc_used and mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET:
        raise MessageRejected("force setpoints are not supported")
    values: list[float] = []
    if pos_used:
        values += [msg.x, msg.y, msg.z]
    if vel_used:
        values += [msg.vx, msg.vy, msg.vz]
    if acc_used:
        values += [msg.afx, msg.afy, msg.afz]
    if yaw_used:
        values.append(msg.yaw)
    if not all(math.isfinite(v) for v in values):
        raise MessageRejected(f"non-finite values {values}")
    if frame == M.MAV_FRAME_BODY_NED and pos_used:
        raise MessageRejected("positions in BODY_NED are not supported")
    c, s = math.cos(yaw), math.sin(yaw)

    def to_ned(v: Vec3) -> Vec3:
        if frame == M.MAV_FRAME_BODY_NED:
            return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
        return v

    return Setpoint(
        time=now,
        position=(float(msg.x), float(msg.y), float(msg.z)) if pos_used else None,
        velocity=to_ned((float(msg.vx), float(msg.vy), float(msg.vz))) if vel_used else None,
        acceleration=to_ned((float(msg.afx), float(msg.afy), float(msg.afz)))
        if acc_used
        else None,
        yaw=wrap_pi(float(msg.yaw)) if yaw_used else None,
    )
