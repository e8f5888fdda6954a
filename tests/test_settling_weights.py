"""The settling weights (planner/admm/model.py `round_config`): near its target a drone plans
with a stiffer, critically damped objective, so it arrives without the seed's overshoot and
slow return, on the ideal plant and in the centralised baseline alike."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.linalg

from planner.admm.model import model_for, round_config, settling_config
from planner.baselines.cost import prediction_cost
from planner.config import PlannerConfig
from planner.mpc import fly_ideal
from planner.scenarios.scenario import parse_scenario

TOLERANCE = 0.05
"""[m] The goal tolerance an arrival is judged by (the fuzz campaign's)."""


def fly_one(distance: float, **planner: float) -> tuple[float, float]:
    """One drone from rest to rest `distance` [m] along x at max_acc 1 m/s^2: its arrival
    (from when it stays within TOLERANCE) [s] and how far it passed the goal [m]."""
    doc = {"name": "settle", "duration": 15.0, "planner": dict(planner),
           "graph": {"kind": "complete"},
           "drones": [{"start": [0.0, 0.0, 1.5], "goal": [distance, 0.0, 1.5]}]}
    flight = fly_ideal(parse_scenario(doc, source="settle"))
    p = flight.positions[:, 0]
    error = np.linalg.norm(p - [distance, 0.0, 1.5], axis=-1)
    outside = np.flatnonzero(error > TOLERANCE)
    assert outside[-1] < len(error) - 1, "never arrived"
    return float(flight.t[outside[-1] + 1]), float((p[:, 0] - distance).max())


@pytest.mark.parametrize("distance", [1.0, 3.0, 6.0])
def test_a_drone_arrives_without_overshoot_close_to_its_straight_line_time(
    distance: float,
) -> None:
    """Rest to rest at max_acc takes 2 sqrt(d / a); the seed's weights pass the goal by 4 % of
    the way (0.12 m at 3 m) and come back at 1 rad/s: 6.9 s at 3 m, 8.2 s at 6 m."""
    arrival, overshoot = fly_one(distance)
    straight = 2.0 * np.sqrt(distance / 1.0)
    assert overshoot < 0.01
    assert arrival < 1.3 * straight + 0.6, (arrival, straight)


def test_without_a_radius_the_seeds_weights_overshoot() -> None:
    """The same flight with settle_radius = 0 (the seed's weights throughout): what the
    settling weights remove."""
    arrival, overshoot = fly_one(3.0, settle_radius=0.0)
    assert overshoot > 0.08 and arrival > 6.0


def test_the_settling_weights_damp_the_closed_loop_critically() -> None:
    """The unconstrained plan is the LQR of the (discrete) double integrator: with the
    settling weights its two closed-loop poles are real and nearly equal, and twice as fast
    as the seed's complex pair (natural frequency (q / r)^(1/4))."""
    cfg = PlannerConfig()
    model = model_for(cfg)

    def poles(c: PlannerConfig) -> np.ndarray:
        Q = np.diag([c.q_position, c.q_velocity])
        R = np.array([[c.r_acceleration]])
        P = scipy.linalg.solve_discrete_are(model.A, model.B, Q, R)
        K = np.linalg.solve(R + model.B.T @ P @ model.B, model.B.T @ P @ model.A)
        return np.log(np.linalg.eigvals(model.A - model.B @ K).astype(complex)) / cfg.dt

    seed, settle = poles(cfg), poles(settling_config(cfg))
    assert np.abs(seed.imag).max() > 0.3  # underdamped
    assert np.abs(settle.imag).max() < 0.05 * np.abs(settle.real).max()
    assert np.abs(settle).mean() > 1.8 * np.abs(seed).mean()


def test_the_round_weights_switch_by_distance_and_speed() -> None:
    cfg = PlannerConfig()
    r = np.array([1.0, 0.0, 0.0])
    assert round_config(cfg, np.zeros(3), np.zeros(3), r) is cfg  # 1 m away, at rest
    assert round_config(cfg, np.array([0.6, 0, 0]), np.zeros(3), r) == settling_config(cfg)
    # 1 m away at 0.6 m/s: within the radius by the next replan
    assert round_config(cfg, np.zeros(3), np.array([0.6, 0, 0]), r) == settling_config(cfg)
    off = dataclasses.replace(cfg, settle_radius=0.0)
    assert round_config(off, r, np.zeros(3), r) is off


def test_the_baselines_cost_uses_the_same_weights() -> None:
    """The centralised baseline minimises `prediction_cost`: near the target it is the
    settling objective's, so the side-by-side compares the same problem."""
    cfg = PlannerConfig()
    p0, v0, r = np.array([0.8, 0.0, 1.5]), np.zeros(3), np.array([1.0, 0.0, 1.5])
    u = np.zeros((cfg.horizon, 3))
    near = prediction_cost(cfg, p0, v0, r, u)
    assert near == pytest.approx(prediction_cost(settling_config(cfg), p0, v0, r, u))
    assert near > 5.0 * prediction_cost(dataclasses.replace(cfg, settle_radius=0.0),
                                        p0, v0, r, u)
