"""Quaternion and Euler conversions, checked against scipy's Rotation."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from flightmath.quaternion import (
    euler_from_quaternion,
    is_unit_quaternion,
    quaternion_from_euler,
    wrap_pi,
)

roll_st = st.floats(-3.1, 3.1)
pitch_st = st.floats(-1.5, 1.5)
yaw_st = st.floats(-3.1, 3.1)


@settings(max_examples=200, deadline=None)
@given(roll=roll_st, pitch=pitch_st, yaw=yaw_st)
def test_round_trip(roll: float, pitch: float, yaw: float) -> None:
    q = quaternion_from_euler(roll, pitch, yaw)
    assert is_unit_quaternion(q, tolerance=1e-12)
    r, p, y = euler_from_quaternion(q)
    assert (r, p, wrap_pi(y - yaw)) == pytest.approx((roll, pitch, 0.0), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(roll=roll_st, pitch=pitch_st, yaw=yaw_st)
def test_quaternion_is_scipys_zyx_body_to_ned_rotation(
    roll: float, pitch: float, yaw: float
) -> None:
    x, y, z, w = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat()
    ours = np.array(quaternion_from_euler(roll, pitch, yaw))
    theirs = np.array([w, x, y, z])
    sign = 1.0 if float(ours @ theirs) >= 0 else -1.0  # q and -q are the same rotation
    np.testing.assert_allclose(ours, sign * theirs, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(q=st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: math.sqrt(sum(c * c for c in q)) > 0.1
))
def test_euler_of_any_quaternion_is_scipys(q: list[float]) -> None:
    w, x, y, z = q
    with warnings.catch_warnings():  # scipy warns at gimbal lock, skipped below
        warnings.simplefilter("ignore", UserWarning)
        yaw, pitch, roll = Rotation.from_quat([x, y, z, w]).as_euler("ZYX")
    if abs(abs(pitch) - math.pi / 2) < 1e-3:
        return  # at gimbal lock roll and yaw are not unique
    ours = euler_from_quaternion(q)
    difference = [wrap_pi(a - b) for a, b in zip(ours, (roll, pitch, yaw))]  # -pi is pi
    assert difference == pytest.approx([0.0, 0.0, 0.0], abs=1e-7)


def test_checks() -> None:
    assert is_unit_quaternion([1.0, 0.0, 0.0, 0.0])
    assert is_unit_quaternion([1.005, 0.0, 0.0, 0.0])
    assert not is_unit_quaternion([math.nan, 0, 0, 0])
    assert not is_unit_quaternion([1.1, 0, 0, 0])
    assert not is_unit_quaternion([1.0, 0, 0])
    with pytest.raises(ValueError, match="no direction"):
        euler_from_quaternion([0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="no direction"):
        euler_from_quaternion([math.inf, 0.0, 0.0, 0.0])


def test_non_unit_quaternions_are_normalised() -> None:
    q = quaternion_from_euler(0.1, -0.2, 0.3)
    assert euler_from_quaternion([2.0 * c for c in q]) == pytest.approx((0.1, -0.2, 0.3))


@given(st.floats(-100.0, 100.0))
def test_wrap_pi_lands_in_half_open_range_and_keeps_the_angle(angle: float) -> None:
    w = wrap_pi(angle)
    assert -math.pi <= w < math.pi
    assert math.cos(w) == pytest.approx(math.cos(angle), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(angle), abs=1e-9)
