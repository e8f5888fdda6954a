"""The firmware state machine and the setpoint readers, offline: no sockets, stepped by hand."""

from __future__ import annotations

import math

import pytest

from sim.autopilot.firmware import LAND_DISARM_DELAY, LAND_SPEED, Firmware, Setpoint
from sim.autopilot.modes import Mode
from sim.autopilot.rejections import CommandRejected, MessageRejected
from sim.link import mavlink as M
from sim.mavlink.offboard import setpoint_from_attitude_target, setpoint_from_position_target
from sim.params import VehicleParams
from sim.physics import AttitudeCommand, Quadrotor

ENCODER = M.MAVLink(None, srcSystem=255, srcComponent=190)
LEVEL = AttitudeCommand(0.0, 0.0, 0.0, 0.5)


class Changes:
    """Counts the firmware's mode and arming announcements."""

    def __init__(self) -> None:
        self.count = 0

    def __call__(self) -> None:
        self.count += 1


def firmware(airborne: bool = True, **params: float) -> tuple[Firmware, Changes]:
    p = VehicleParams(**params)  # type: ignore[arg-type]
    z = -2.0 if airborne else 0.0
    quad = Quadrotor(p, (0.0, 0.0, z), airborne=airborne)
    changes = Changes()
    return Firmware(1, p, quad, airborne, changes), changes


def run(fw: Firmware, seconds: float) -> None:
    for _ in range(int(round(seconds / fw.physics.dt))):
        fw.step()


def test_offboard_needs_a_stream_and_falls_back_to_hold_after_the_timeout() -> None:
    fw, changes = firmware(offboard_timeout=0.3)
    with pytest.raises(CommandRejected) as e:
        fw.request_mode(Mode.OFFBOARD)
    assert e.value.result == M.MAV_RESULT_TEMPORARILY_REJECTED and fw.mode is Mode.HOLD
    fw.setpoint = Setpoint(time=fw.time, attitude=LEVEL)
    fw.request_mode(Mode.OFFBOARD)
    assert fw.mode is Mode.OFFBOARD and changes.count == 1
    run(fw, 0.28)
    assert fw.mode is Mode.OFFBOARD
    run(fw, 0.04)
    assert fw.mode is Mode.HOLD and changes.count == 2


def test_stale_setpoints_do_not_enter_offboard() -> None:
    fw, _ = firmware()
    fw.setpoint = Setpoint(time=fw.time, attitude=LEVEL)
    run(fw, 0.6)  # older than OFFBOARD_ENTRY_MAX_AGE
    with pytest.raises(CommandRejected):
        fw.request_mode(Mode.OFFBOARD)


def test_disarm_in_flight_only_when_forced() -> None:
    fw, changes = firmware()
    with pytest.raises(CommandRejected, match="disarm denied in flight"):
        fw.request_arm(False, force=False)
    assert fw.armed and changes.count == 0
    fw.request_arm(False, force=True)
    assert not fw.armed and not fw.physics.motors_on and changes.count == 1


def test_takeoff_climbs_then_holds_and_land_disarms_on_the_ground() -> None:
    fw, _ = firmware(airborne=False, takeoff_altitude=1.5)
    with pytest.raises(CommandRejected, match="takeoff while disarmed"):
        fw.request_takeoff(math.nan)
    fw.request_arm(True, force=False)
    fw.request_takeoff(math.nan)
    assert fw.mode is Mode.TAKEOFF and fw.landed_state() == M.MAV_LANDED_STATE_ON_GROUND
    run(fw, 6.0)
    assert fw.mode is Mode.HOLD and fw.physics.z == pytest.approx(-1.5, abs=0.2)
    fw.request_land()
    started = fw.time
    assert fw.landed_state() == M.MAV_LANDED_STATE_LANDING
    while not fw.physics.on_ground and fw.time < 20.0:
        fw.step()
    touchdown = fw.time
    assert touchdown - started > 0.8 * 1.5 / LAND_SPEED  # a descent, not a fall
    run(fw, LAND_DISARM_DELAY - 0.1)
    assert fw.armed  # the disarm waits on the ground first
    run(fw, 0.2)
    assert not fw.armed
    with pytest.raises(CommandRejected, match="already landed"):
        fw.request_land()


def test_takeoff_altitude_is_amsl_and_range_checked() -> None:
    fw, _ = firmware()
    with pytest.raises(CommandRejected) as e:
        fw.request_takeoff(fw.params.home_alt_m + 200.0)
    assert e.value.result == M.MAV_RESULT_DENIED and fw.mode is Mode.HOLD
    fw.request_takeoff(fw.params.home_alt_m + 4.0)
    assert fw.hold_position[2] == -4.0


def test_hold_entered_while_moving_brakes_to_px4s_stop_point() -> None:
    """PX4's Hold: the hold point is v (v / (2 MPC_ACC_HOR) + 0.6) ahead, at the altitude of
    the switch; the vehicle gets there on a jerk-limited trajectory (no position step: it
    decelerates within MPC_ACC_HOR, ramping up no faster than MPC_JERK_AUTO allows)."""
    fw, _ = firmware()
    fw.setpoint = Setpoint(time=fw.time, attitude=LEVEL)
    fw.request_mode(Mode.OFFBOARD)
    fw.physics.vx, fw.physics.vy, fw.physics.vz = 2.0, 0.0, -0.5
    fw.set_mode(Mode.HOLD, "test")
    assert fw.hold_position == pytest.approx((2.0 * (2.0 / 6.0 + 0.6), 0.0, -2.0))
    speeds, accelerations = [], []
    for _ in range(int(6.0 / fw.physics.dt)):
        fw.step()
        speeds.append(fw.physics.vx)
        accelerations.append(fw.physics.ax)
    p = fw.physics
    assert (p.x, p.y, p.z) == pytest.approx(fw.hold_position, abs=0.03)
    assert math.hypot(p.vx, p.vy) < 0.02
    assert min(accelerations) > -3.0 * 1.15  # MPC_ACC_HOR, with the attitude lag's overshoot
    dt = fw.physics.dt
    # the deceleration builds up over ~0.5 s (jerk-limited), not at once as a position step did
    assert -accelerations[int(0.1 / dt)] < 1.0
    assert max(speeds) <= 2.0 + 1e-6


def test_offboard_loss_action_land_descends() -> None:
    fw, _ = firmware(offboard_timeout=0.3, offboard_loss_action=4)
    fw.setpoint = Setpoint(time=fw.time, attitude=LEVEL)
    fw.request_mode(Mode.OFFBOARD)
    run(fw, 0.35)
    assert fw.mode is Mode.LAND


def attitude_target(mask: int, q: list[float], rates: tuple[float, float, float], thrust: float):
    return ENCODER.set_attitude_target_encode(0, 1, 1, mask, q, *rates, thrust)


def test_attitude_target_reads_quaternion_and_thrust() -> None:
    q = [math.cos(0.05), 0.0, math.sin(0.05), 0.0]  # pitch 0.1 rad
    sp = setpoint_from_attitude_target(attitude_target(0b111, q, (0, 0, 0), 0.6), 2.0, LEVEL, 0.5)
    assert sp.time == 2.0 and sp.attitude is not None
    att = sp.attitude
    assert (att.roll, att.pitch, att.yaw, att.thrust) == pytest.approx((0.0, 0.1, 0.0, 0.6))
    assert att.body_rates is None


def test_attitude_target_rates_move_the_tracked_attitude_and_keep_the_thrust() -> None:
    mask = M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE | M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
    tracked = AttitudeCommand(0.2, -0.1, 1.0, 0.55)
    msg = attitude_target(mask, [1, 0, 0, 0], (0.0, 0.0, 0.3), 0.0)
    att = setpoint_from_attitude_target(msg, 0.0, tracked, 0.42).attitude
    assert att == AttitudeCommand(0.2, -0.1, 1.0, 0.42, (0.0, 0.0, 0.3))


@pytest.mark.parametrize(
    ("mask", "q", "thrust", "why"),
    [
        (0b111 | M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE, [1, 0, 0, 0], 0.5, "ignores both"),
        (0b111, [0.5, 0, 0, 0], 0.5, "not a finite unit quaternion"),
        (0b111, [1, 0, 0, 0], 1.5, "outside"),
    ],
)
def test_attitude_targets_that_cannot_be_flown_are_rejected(
    mask: int, q: list[float], thrust: float, why: str
) -> None:
    with pytest.raises(MessageRejected, match=why):
        setpoint_from_attitude_target(attitude_target(mask, q, (0, 0, 0), thrust), 0.0, LEVEL, 0.5)


def position_target(frame: int, mask: int, xyz=(0, 0, 0), v=(0, 0, 0), yaw: float = 0.0):
    return ENCODER.set_position_target_local_ned_encode(
        0, 1, 1, frame, mask, *xyz, *v, 0, 0, 0, yaw, 0
    )


def test_body_velocity_is_turned_into_ned_by_the_heading() -> None:
    mask = 0b111 | 0b111000000 | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | 0b100000000000
    msg = position_target(M.MAV_FRAME_BODY_NED, mask, v=(1.0, 0.0, 0.0))
    sp = setpoint_from_position_target(msg, 1.0, math.pi / 2)  # facing east
    assert sp.position is None and sp.acceleration is None and sp.yaw is None
    assert sp.velocity == pytest.approx((0.0, 1.0, 0.0))


def test_position_target_wraps_yaw_and_refuses_body_positions() -> None:
    mask = 0b111111000 | 0b100000000000  # position and yaw
    sp = setpoint_from_position_target(
        position_target(M.MAV_FRAME_LOCAL_NED, mask, xyz=(1.0, 2.0, -3.0), yaw=4.0), 0.0, 0.0
    )
    assert sp.position == (1.0, 2.0, -3.0) and sp.yaw == pytest.approx(4.0 - 2 * math.pi)
    with pytest.raises(MessageRejected, match="BODY_NED"):
        setpoint_from_position_target(position_target(M.MAV_FRAME_BODY_NED, mask), 0.0, 0.0)
    with pytest.raises(MessageRejected, match="coordinate_frame"):
        setpoint_from_position_target(position_target(M.MAV_FRAME_GLOBAL, mask), 0.0, 0.0)
