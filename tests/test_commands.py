"""The seed's command option: accelerations from planned positions."""

from __future__ import annotations

import numpy as np

from planner.admm.commands import accelerations_from_positions


def test_second_difference_of_a_parabola_is_its_acceleration() -> None:
    dt = 0.1
    t = np.arange(11) * dt
    w = np.stack([0.5 * 0.8 * t**2, -0.5 * 0.2 * t**2, t], axis=1)
    a = accelerations_from_positions(w, dt)
    assert a.shape == (10, 3)
    np.testing.assert_allclose(a, np.tile([0.8, -0.2, 0.0], (10, 1)), atol=1e-9)
