"""Attitude + thrust from acceleration (seed eq. 15), the forward model, and normalised thrust."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from flightmath.attitude import (
    GRAVITY,
    MIN_LIFT,
    Attitude,
    acceleration_from_attitude,
    attitude_from_acceleration,
    normalised_thrust,
)

acc = st.floats(-6.0, 6.0, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(ax=acc, ay=acc, az=st.floats(-6.0, 6.0), yaw=st.floats(-math.pi, math.pi))
def test_round_trip_gives_the_acceleration_back(
    ax: float, ay: float, az: float, yaw: float
) -> None:
    a = np.array([ax, ay, az])
    att = attitude_from_acceleration(a, yaw)
    np.testing.assert_allclose(acceleration_from_attitude(att), a, atol=1e-9)
    assert att.thrust > 0 and att.yaw == yaw


@settings(max_examples=100, deadline=None)
@given(ax=acc, ay=acc, az=acc, yaw=st.floats(-math.pi, math.pi))
def test_tuples_and_arrays_give_the_same_attitude(
    ax: float, ay: float, az: float, yaw: float
) -> None:
    assert attitude_from_acceleration((ax, ay, az), yaw) == attitude_from_acceleration(
        np.array([ax, ay, az]), yaw
    )


@settings(max_examples=200, deadline=None)
@given(
    roll=st.floats(-1.5, 1.5),
    pitch=st.floats(-1.5, 1.5),
    yaw=st.floats(-math.pi, math.pi),
    thrust=st.floats(0.0, 30.0),
)
def test_forward_model_is_thrust_along_body_minus_z_rotated_by_scipy(
    roll: float, pitch: float, yaw: float, thrust: float
) -> None:
    body_to_ned = Rotation.from_euler("ZYX", [yaw, pitch, roll])
    north, east, down = body_to_ned.apply([0.0, 0.0, -thrust]) + [0.0, 0.0, GRAVITY]
    a = acceleration_from_attitude(Attitude(roll, pitch, yaw, thrust))
    np.testing.assert_allclose(a, [north, east, -down], atol=1e-9)


def test_matches_the_seeds_equation_15_with_its_labels() -> None:
    """The seed's Phi is our pitch, its theta our roll; T = m (a_z + g) / (cos Phi cos theta)."""
    a = np.array([0.4, -0.3, 0.2])
    yaw = 0.7
    phi = math.atan2(-a[0] * math.cos(yaw) - a[1] * math.sin(yaw), a[2] + GRAVITY)
    theta = math.atan2(
        (-a[0] * math.sin(yaw) + a[1] * math.cos(yaw)) * math.cos(phi), a[2] + GRAVITY
    )
    att = attitude_from_acceleration(a, yaw)
    assert math.isclose(att.pitch, phi, abs_tol=1e-12)
    assert math.isclose(att.roll, theta, abs_tol=1e-12)
    assert math.isclose(att.thrust, (a[2] + GRAVITY) / (math.cos(phi) * math.cos(theta)))


def test_pitch_forward_accelerates_north() -> None:
    tilt = math.radians(10)
    att = Attitude(roll=0.0, pitch=-tilt, yaw=0.0, thrust=GRAVITY / math.cos(tilt))
    a = acceleration_from_attitude(att)
    assert math.isclose(a[0], GRAVITY * math.tan(math.radians(10)), rel_tol=1e-9)
    assert abs(a[2]) < 1e-9


def test_roll_right_accelerates_east_at_yaw_zero_and_south_at_yaw_east() -> None:
    tilt = math.radians(10)
    east = acceleration_from_attitude(Attitude(tilt, 0.0, 0.0, GRAVITY / math.cos(tilt)))
    assert east[1] > 0 and abs(east[0]) < 1e-9
    south = acceleration_from_attitude(Attitude(tilt, 0.0, math.pi / 2, GRAVITY / math.cos(tilt)))
    assert south[0] < 0 and abs(south[1]) < 1e-9


def test_falling_faster_than_gravity_is_clipped_not_flown_inverted() -> None:
    att = attitude_from_acceleration((1.0, 0.0, -2.0 * GRAVITY))
    assert abs(att.pitch) < math.pi / 2
    assert att.thrust == pytest.approx(math.hypot(1.0, MIN_LIFT * GRAVITY))


def test_hover_is_level_at_hover_thrust() -> None:
    att = attitude_from_acceleration((0.0, 0.0, 0.0), yaw=1.0)
    assert (att.roll, att.pitch, att.thrust) == (0.0, 0.0, GRAVITY)
    assert normalised_thrust(att.thrust, 0.37) == pytest.approx(0.37, rel=1e-15)


@pytest.mark.parametrize(
    ("specific", "hover", "expected"),
    [(GRAVITY, 0.5, 0.5), (2 * GRAVITY, 0.5, 1.0), (3 * GRAVITY, 0.5, 1.0), (-1.0, 0.5, 0.0)],
)
def test_normalised_thrust_is_linear_in_specific_thrust_and_clipped(
    specific: float, hover: float, expected: float
) -> None:
    assert normalised_thrust(specific, hover) == pytest.approx(expected)
