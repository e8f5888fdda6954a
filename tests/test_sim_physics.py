"""Physics, control and modes, offline (no sockets)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flightmath.attitude import GRAVITY, normalised_thrust, tilt_and_thrust
from sim.autopilot.control import PositionController
from sim.autopilot.modes import Mode, decode_custom_mode, encode_custom_mode, mode_from_px4
from sim.exceptions import ParamsError
from sim.fleet import SimFleet, Spawn
from sim.link import mavlink as M
from sim.params import VehicleParams
from sim.physics import AttitudeCommand, Quadrotor, limit_tilt

CLEAN = VehicleParams(drag=0.0)


def speed(quad: Quadrotor) -> float:
    """Speed magnitude in [m/s]."""
    return math.sqrt(quad.vx**2 + quad.vy**2 + quad.vz**2)


def fly(quad: Quadrotor, seconds: float) -> None:
    for _ in range(int(round(seconds / quad.dt))):
        quad.step()


def test_hover_thrust_holds_altitude() -> None:
    quad = Quadrotor(VehicleParams(), (0.0, 0.0, -5.0))
    quad.set_command(AttitudeCommand(0.0, 0.0, 0.0, 0.5))
    fly(quad, 3.0)
    assert quad.z == pytest.approx(-5.0, abs=1e-9) and speed(quad) < 1e-9


def test_pitch_at_level_flight_thrust_accelerates_g_tan_pitch() -> None:
    quad = Quadrotor(CLEAN, (0.0, 0.0, -5.0))
    pitch = math.radians(-10.0)
    quad.set_command(AttitudeCommand(0.0, pitch, 0.0, 0.5 / math.cos(pitch)))
    fly(quad, 1.0)  # attitude settles (tau 0.06 s)
    v0 = quad.vx
    fly(quad, 1.0)
    assert quad.vx - v0 == pytest.approx(GRAVITY * math.tan(math.radians(10.0)), rel=1e-3)
    assert quad.ax == pytest.approx(GRAVITY * math.tan(math.radians(10.0)), rel=1e-6)
    assert abs(quad.az) < 1e-6


def test_heading_rotates_the_thrust() -> None:
    quad = Quadrotor(CLEAN, (0.0, 0.0, -5.0), yaw=math.pi / 2)  # facing east
    pitch = math.radians(-10.0)
    quad.set_command(AttitudeCommand(0.0, pitch, math.pi / 2, 0.5 / math.cos(pitch)))
    fly(quad, 1.0)
    assert quad.ay == pytest.approx(GRAVITY * math.tan(math.radians(10.0)), rel=1e-6)
    assert abs(quad.ax) < 1e-9


def test_attitude_and_thrust_are_first_order_lags() -> None:
    p = VehicleParams(attitude_tau=0.1, thrust_tau=0.05)
    quad = Quadrotor(p, (0.0, 0.0, -50.0))
    quad.set_command(AttitudeCommand(0.2, 0.0, 0.0, 0.7))
    fly(quad, 0.1)
    assert quad.roll == pytest.approx(0.2 * (1 - math.exp(-1.0)), rel=1e-3)
    assert quad.thrust == pytest.approx(0.5 + 0.2 * (1 - math.exp(-2.0)), rel=1e-3)


def test_max_tilt_is_enforced() -> None:
    quad = Quadrotor(VehicleParams(max_tilt=0.5), (0.0, 0.0, -50.0))
    quad.set_command(AttitudeCommand(1.2, 1.2, 0.0, 0.5))
    fly(quad, 1.0)
    tilt = math.acos(math.cos(quad.roll) * math.cos(quad.pitch))
    assert tilt <= 0.5 + 1e-6 and tilt == pytest.approx(0.5, abs=0.01)


@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.1, 1.4))
def test_limit_tilt_property(roll: float, pitch: float, max_tilt: float) -> None:
    r, p = limit_tilt(roll, pitch, max_tilt)
    assert math.acos(min(1.0, math.cos(r) * math.cos(p))) <= max_tilt + 1e-9
    assert abs(r) <= abs(roll) + 1e-12 and abs(p) <= abs(pitch) + 1e-12


def test_ground_and_disarmed() -> None:
    quad = Quadrotor(VehicleParams(), (0.0, 0.0, 0.0), airborne=False)
    quad.set_command(AttitudeCommand(0.0, 0.0, 0.0, 0.4))
    quad.motors_on = True
    fly(quad, 1.0)
    assert quad.on_ground and quad.z == 0.0  # below hover thrust: stays down
    quad.set_command(AttitudeCommand(0.0, 0.0, 0.0, 0.6))
    fly(quad, 1.0)
    assert not quad.on_ground and quad.z < -0.5
    quad.motors_on = False  # motors off: it falls and stops on the ground
    fly(quad, 3.0)
    assert quad.on_ground and quad.z == 0.0 and speed(quad) == 0.0


def test_drag_and_wind() -> None:
    p = VehicleParams(drag=0.5, wind_ned=(2.0, 0.0, 0.0))
    quad = Quadrotor(p, (0.0, 0.0, -50.0))
    quad.set_command(AttitudeCommand(0.0, 0.0, 0.0, 0.5))
    fly(quad, 20.0)  # terminal velocity: drifts with the wind
    assert quad.vx == pytest.approx(2.0, abs=1e-3)


def test_thrust_gain_and_a_constant_force_are_disturbances() -> None:
    """thrust_gain 0.9: the hover thrust holds only 90 % of the weight (0.1 g down); force_ned
    (0.3, -0.6, 0) N on 1.5 kg: 0.2 m/s^2 north, 0.4 west."""
    p = VehicleParams(drag=0.0, mass=1.5, thrust_gain=0.9, force_ned=(0.3, -0.6, 0.0))
    quad = Quadrotor(p, (0.0, 0.0, -50.0))
    quad.set_command(AttitudeCommand(0.0, 0.0, 0.0, p.hover_thrust))
    fly(quad, 1.0)
    assert quad.az == pytest.approx(0.1 * GRAVITY, rel=1e-3)  # NED: down
    assert (quad.ax, quad.ay) == pytest.approx((0.2, -0.4), rel=1e-6)
    assert quad.vx == pytest.approx(0.2, rel=1e-2)
    with pytest.raises(ParamsError, match="thrust_gain"):
        VehicleParams(thrust_gain=0.0)
    with pytest.raises(ParamsError, match="force_ned"):
        VehicleParams(force_ned=(0.0, 0.0))  # type: ignore[arg-type]


def test_gusts_are_seeded() -> None:
    def run(seed: int) -> tuple[float, float]:
        quad = Quadrotor(VehicleParams(gust_std=1.0, drag=0.3, seed=seed), (0.0, 0.0, -50.0))
        quad.set_command(AttitudeCommand(0.0, 0.0, 0.0, 0.5))
        fly(quad, 2.0)
        return quad.x, quad.y

    assert run(1) == run(1)
    assert run(1) != run(2)


def test_noise_only_in_telemetry_and_seeded() -> None:
    p = VehicleParams(position_noise_std=0.1, seed=3)
    fleet = SimFleet([Spawn((0.0, 0.0, -1.0))], params=p)
    v = fleet.vehicles[0]
    a = v.telemetry.build(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    b = v.telemetry.build(M.MAVLINK_MSG_ID_LOCAL_POSITION_NED)
    assert a.x != b.x and abs(a.x) < 1.0
    assert fleet.truth(0).position_ned == (0.0, 0.0, -1.0)


@given(
    st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), st.floats(-3.1, 3.1)
)
@settings(max_examples=200, deadline=None)
def test_attitude_from_acceleration_round_trip(ax: float, ay: float, az: float, yaw: float) -> None:
    """The attitude + thrust the controller picks (flightmath's conversion, NED flipped to z up)
    gives the asked NED acceleration in the physics."""
    roll, pitch, specific = tilt_and_thrust(ax, ay, -az, yaw)
    thrust = normalised_thrust(specific, 0.5)
    quad = Quadrotor(VehicleParams(drag=0.0, max_tilt=1.4), (0.0, 0.0, -100.0), yaw=yaw)
    quad.roll, quad.pitch, quad.thrust = roll, pitch, thrust
    quad.set_command(AttitudeCommand(roll, pitch, yaw, thrust))
    quad.step()
    assert (quad.ax, quad.ay, quad.az) == pytest.approx((ax, ay, az), abs=1e-6)


@given(st.integers(0, 255), st.integers(0, 255))
def test_custom_mode_round_trip(main: int, sub: int) -> None:
    assert decode_custom_mode(encode_custom_mode(main, sub)) == (main, sub)


def test_px4_modes() -> None:
    assert Mode.OFFBOARD.custom_mode == 6 << 16
    assert Mode.HOLD.custom_mode == (4 << 16) | (3 << 24)
    assert Mode.TAKEOFF.custom_mode == (4 << 16) | (2 << 24)
    assert Mode.LAND.custom_mode == (4 << 16) | (6 << 24)
    assert Mode.POSCTL.custom_mode == 3 << 16
    assert mode_from_px4(4, 3) is Mode.HOLD and mode_from_px4(4, 0) is Mode.HOLD
    assert mode_from_px4(6, 0) is Mode.OFFBOARD and mode_from_px4(3, 0) is Mode.POSCTL
    assert mode_from_px4(1, 0) is None and mode_from_px4(4, 5) is None


def test_hold_controller_returns_to_target() -> None:
    p = VehicleParams()
    quad = Quadrotor(p, (1.0, -1.0, -3.0))
    quad.vx = 2.0
    ctrl = PositionController(p.hover_thrust, p.max_tilt)
    for _ in range(int(8.0 / quad.dt)):
        quad.set_command(
            ctrl.update((quad.x, quad.y, quad.z), (quad.vx, quad.vy, quad.vz), 0.0,
                        target_position=(0.0, 0.0, -2.0))
        )
        quad.step()
    assert math.dist((quad.x, quad.y, quad.z), (0.0, 0.0, -2.0)) < 0.05
    assert speed(quad) < 0.05


def test_params_validation() -> None:
    with pytest.raises(ParamsError) as e:
        VehicleParams(hover_thrust=1.5)
    assert e.value.name == "hover_thrust" and "in [0.05, 0.95]" in str(e.value)
    with pytest.raises(ParamsError, match="physics_rate_hz"):
        VehicleParams(physics_rate_hz=100.0)
    with pytest.raises(ParamsError, match="finite"):
        VehicleParams(mass=math.inf)
