"""Vehicle NED <-> fleet frame conversions."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from gcs.estimation.frames import (
    fleet_to_ned,
    ned_to_fleet,
    vector_fleet_to_ned,
    vector_ned_to_fleet,
)

finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
vectors = st.tuples(finite, finite, finite)


def test_known_point() -> None:
    # 2 m below... no: d = -2 is 2 m up; the origin sits at (10, -5, 1) in the fleet frame.
    assert np.allclose(ned_to_fleet([1.0, 2.0, -2.0], [10.0, -5.0, 1.0]), [11.0, -3.0, 3.0])
    assert np.allclose(fleet_to_ned([11.0, -3.0, 3.0], [10.0, -5.0, 1.0]), [1.0, 2.0, -2.0])
    assert np.allclose(vector_ned_to_fleet([0.5, -0.5, 1.0]), [0.5, -0.5, -1.0])


@given(vectors, vectors)
def test_position_round_trip(p: tuple[float, float, float], offset: tuple[float, ...]) -> None:
    back = ned_to_fleet(fleet_to_ned(p, offset), offset)
    assert np.allclose(back, p, atol=1e-9 * (1 + np.abs(offset).max()))
    again = fleet_to_ned(ned_to_fleet(p, offset), offset)
    assert np.allclose(again, p, atol=1e-9 * (1 + np.abs(offset).max()))


@given(vectors)
def test_vector_round_trip_and_up_is_minus_down(v: tuple[float, float, float]) -> None:
    assert np.allclose(vector_ned_to_fleet(vector_fleet_to_ned(v)), v)
    assert vector_ned_to_fleet(v)[2] == -v[2]


def test_arrays_of_points() -> None:
    ned = np.arange(12.0).reshape(4, 3)
    fleet = ned_to_fleet(ned, [1.0, 1.0, 1.0])
    assert fleet.shape == (4, 3)
    assert np.allclose(fleet_to_ned(fleet, [1.0, 1.0, 1.0]), ned)
