"""The reported velocity's slow error is removed against the positions
(gcs.estimation.velocity_bias): the filter on its own, and a station whose vehicles report
velocities 0.4 m/s off (as PX4 SITL's EKF did) reaching its goals only with it."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from station_fakes import ScriptedPlanner, fake_station, line_scenario, wait_until
from virtual_time import VirtualClock, run_virtual

from gcs.estimation.velocity_bias import VelocityBiasObserver

DT = 0.02  # [s] telemetry period


def _fly(bias: np.ndarray, amplitude: np.ndarray, seconds: float, seed: int) -> np.ndarray:
    """Corrected-minus-true velocity [m/s] over the last 2 s of a wobbling flight whose
    positions come quantised to 1 cm with 1 cm noise and whose velocity is off by `bias`."""
    rng = np.random.default_rng(seed)
    observer = VelocityBiasObserver()
    position = np.zeros(3)
    errors = []
    for k in range(int(seconds / DT)):
        t = k * DT
        velocity = amplitude * np.array([np.sin(0.7 * t), np.cos(0.4 * t), np.sin(1.1 * t)])
        position = position + velocity * DT
        measured = np.round(position + rng.normal(0.0, 0.01, 3), 2)
        corrected = observer.observe(t, measured, velocity + bias)
        if t > seconds - 2.0:
            errors.append(corrected - velocity)
    return np.array(errors)


@settings(max_examples=25, deadline=None)
@given(
    bias=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
    amplitude=st.lists(st.floats(0.0, 2.0), min_size=3, max_size=3),
    seed=st.integers(0, 1000),
)
def test_a_constant_velocity_bias_is_removed(
    bias: list[float], amplitude: list[float], seed: int
) -> None:
    errors = _fly(np.array(bias), np.array(amplitude), 8.0, seed)
    assert np.max(np.abs(errors)) < 0.15  # of up to 1 m/s
    assert np.max(np.abs(errors.mean(axis=0))) < 0.05


def test_repeated_samples_change_nothing_and_a_gap_restarts_from_the_position() -> None:
    observer = VelocityBiasObserver()
    for k in range(200):  # at rest, reported 0.5 m/s east
        observer.observe(k * DT, np.zeros(3), np.array([0.0, 0.5, 0.0]))
    bias = observer.bias.copy()
    assert abs(bias[1] + 0.5) < 0.05
    again = observer.observe(199 * DT, np.array([5.0, 5.0, 5.0]), np.array([0.0, 0.5, 0.0]))
    assert np.array_equal(observer.bias, bias) and abs(again[1]) < 0.05
    # after 1 s of silence a jump in position is a new start, not a velocity
    observer.observe(199 * DT + 1.0, np.array([3.0, 0.0, 0.0]), np.array([0.0, 0.5, 0.0]))
    assert np.array_equal(observer.bias, bias)
    assert np.all(np.isfinite(observer.observe(200.0, np.full(3, np.nan), np.zeros(3))))


def _flight_end_errors(velocity_from_positions: bool) -> np.ndarray:
    scenario = line_scenario()
    planner = ScriptedPlanner(scenario.planner)
    errors: list[float] = []

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(
            scenario,
            clock,
            planner,
            velocity_bias=(0.0, 0.4, 0.0),  # east
            velocity_from_positions=velocity_from_positions,
        )
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 8.0)
            for i, drone in enumerate(scenario.drones):
                errors.append(float(np.linalg.norm(gcs.state_of(i)[0] - drone.goal)))
            await gcs.finish()

    run_virtual(main)
    return np.array(errors)


def test_vehicles_whose_velocity_is_off_reach_their_goals_only_with_the_correction() -> None:
    assert np.all(_flight_end_errors(velocity_from_positions=False) > 0.2)  # 0.54 m
    assert np.all(_flight_end_errors(velocity_from_positions=True) < 0.05)
