"""Attitude + thrust from acceleration (seed eq. 15) and back; the seed's command options."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from planner.commands import (
    GRAVITY,
    Attitude,
    acceleration_from_attitude,
    accelerations_from_positions,
    attitude_from_acceleration,
    euler_from_quaternion,
    quaternion_from_euler,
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
    assert att.thrust > 0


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


@settings(max_examples=200, deadline=None)
@given(
    roll=st.floats(-1.4, 1.4), pitch=st.floats(-1.4, 1.4), yaw=st.floats(-3.1, 3.1)
)
def test_quaternion_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = quaternion_from_euler(roll, pitch, yaw)
    assert math.isclose(float(np.linalg.norm(q)), 1.0, rel_tol=1e-12)
    np.testing.assert_allclose(euler_from_quaternion(q), (roll, pitch, yaw), atol=1e-9)


def test_second_difference_of_a_parabola_is_its_acceleration() -> None:
    dt = 0.1
    t = np.arange(11) * dt
    w = np.stack([0.5 * 0.8 * t**2, -0.5 * 0.2 * t**2, t], axis=1)
    a = accelerations_from_positions(w, dt)
    assert a.shape == (10, 3)
    np.testing.assert_allclose(a, np.tile([0.8, -0.2, 0.0], (10, 1)), atol=1e-9)
