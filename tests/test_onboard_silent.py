"""Where a drone whose companion went silent may be (gcs/onboard/silent.py), checked on the
simulator's own failsafe (sim.autopilot: its offboard-loss timeout, PX4's Hold, its physics),
which shares no code with the model the obstacle points come from."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.onboard.messages import DroneReport
from gcs.onboard.silent import SILENT_STEP, silent_braking
from gcs.vehicles.autopilots.braking import SIMULATOR
from planner.config import BrakingEnvelope
from planner.protocol.plan import Plan
from sim.autopilot.firmware import Firmware, Setpoint
from sim.autopilot.modes import Mode
from sim.params import VehicleParams
from sim.physics import AttitudeCommand, Quadrotor

ENVELOPE = BrakingEnvelope(SIMULATOR.delay, SIMULATOR.horizontal, SIMULATOR.vertical,
                            SIMULATOR.jerk, SIMULATOR.spread)
DT = 0.1
TOLERANCE = SILENT_STEP + SIMULATOR.spread + 0.02
"""[m] How far the truth may be from the nearest point: their spacing, the envelope's spread,
and the attitude lag's few centimetres."""


def fly_then_fall_silent(velocity: tuple[float, float, float], roll: float, pitch: float,
                         thrust: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The simulator's vehicle at `velocity` [m/s] flown 1 s on one attitude setpoint (its
    acceleration settled), then no setpoint: its state (p, v, a) at the last setpoint, and
    its truth positions (K, 3) [m] over the 8 s after it."""
    params = VehicleParams(offboard_timeout=0.5)
    quad = Quadrotor(params, (0.0, 0.0, -3.0), airborne=True)
    fw = Firmware(1, params, quad, True, lambda: None)
    command = AttitudeCommand(roll, pitch, 0.0, thrust)
    fw.setpoint = Setpoint(time=fw.time, attitude=command)
    fw.request_mode(Mode.OFFBOARD)
    q = fw.physics
    q.vx, q.vy, q.vz = velocity
    for _ in range(int(1.0 / q.dt)):
        fw.setpoint = Setpoint(time=fw.time, attitude=command)
        fw.step()
    state = (np.array([q.x, q.y, q.z]), np.array([q.vx, q.vy, q.vz]),
             np.array([q.ax, q.ay, q.az]))
    truth = []
    for _ in range(int(8.0 / q.dt)):
        fw.step()
        truth.append((q.x, q.y, q.z))
    assert fw.mode is Mode.HOLD
    return *state, np.array(truth)


def constant_acceleration(p: np.ndarray, v: np.ndarray, a: np.ndarray, t0: float) -> Plan:
    tau = np.arange(31)[:, None] * DT
    return Plan(2, 5, t0, DT, p + v * tau + 0.5 * a * tau**2, v + a * tau,
                np.tile(a, (30, 1)))


@settings(max_examples=12, deadline=None)
@given(
    st.tuples(st.floats(-1.8, 1.8), st.floats(-1.8, 1.8), st.floats(-0.8, 0.8)),
    st.floats(-0.12, 0.12), st.floats(-0.12, 0.12), st.floats(0.42, 0.58),
)
def test_the_simulators_failsafe_stays_among_the_points(
    velocity: tuple[float, float, float], roll: float, pitch: float, thrust: float,
) -> None:
    """Its companion went silent at the last setpoint, its vehicle flying that state on its
    plan: everywhere the vehicle's own failsafe took it (the delay on the last setpoint,
    Hold's braking to its stop point, the climb or descent back to the altitude at the
    switch) is within the points' spacing and the envelope's spread of a point."""
    p, v, a, truth = fly_then_fall_silent(velocity, roll, pitch, thrust)
    silent = 12.3
    plan = constant_acceleration(p, v, a, silent)
    report = DroneReport(2, 5, silent, p, v, np.zeros(3), True, "offboard", flown=plan)
    obstacles = silent_braking(report, ENVELOPE, silent, silent, 30, DT)
    points = np.array([o.positions[0] for o in obstacles])
    assert all(np.ptp(o.positions, axis=0).max() == 0.0 for o in obstacles)  # static
    gap = np.linalg.norm(truth[:, None] - points[None], axis=-1).min(axis=1)
    assert gap.max() <= TOLERANCE, (gap.max(), truth[gap.argmax()])


def test_the_plan_of_its_last_round_counts_too() -> None:
    """Its last report carried the plan it hovered on before that round; the round's plan,
    which its agent put and it took over at t0, accelerated it. Where it may be is where
    either took it, from its report's send to when its next one was due; with neither plan
    known, nothing but its last state (the caller's obstacle)."""
    p, v, a, truth = fly_then_fall_silent((1.2, -0.4, -0.5), 0.05, -0.08, 0.52)
    silent = 20.0
    hover = constant_acceleration(p - v * 0.7, np.zeros(3), np.zeros(3), 19.0)
    moving = constant_acceleration(p, v, a, silent)
    report = DroneReport(2, 5, silent, hover.positions[0], np.zeros(3), np.zeros(3), True,
                         "offboard", flown=hover)
    alone = silent_braking(report, ENVELOPE, 19.2, 20.3, 30, DT)
    both = silent_braking(report, ENVELOPE, 19.2, 20.3, 30, DT, round_plan=moving)
    for obstacles, covered in ((alone, False), (both, True)):
        points = np.array([o.positions[0] for o in obstacles])
        gap = np.linalg.norm(truth[:, None] - points[None], axis=-1).min(axis=1)
        assert bool(gap.max() <= TOLERANCE) is covered, gap.max()
    assert silent_braking(replace(report, flown=None), ENVELOPE, 19.2, 20.3, 30, DT) == []


def test_the_step_before_the_last_setpoint_counts_too() -> None:
    """Its plan accelerated until the very moment its companion went silent and braked from
    then on: its vehicle held the acceleration of the step before (a fallback plan that
    braked from 3.0 s, its companion killed then: it went 0.8 m further than a stop from
    3.0 s). Where it went is covered from the first moment of the window."""
    p, v, a, truth = fly_then_fall_silent((-0.4, 0.4, 0.3), -0.1, 0.1, 0.55)
    silent = 3.0
    accelerations = np.tile(-a, (30, 1))
    accelerations[0] = a  # the step before `silent`: [2.9, 3.0)
    before = constant_acceleration(p - v * DT + 0.5 * a * DT**2, v - a * DT, a, silent - DT)
    start, start_v = before.positions[0], before.velocities[0]
    positions, velocities = [start], [start_v]
    for k in range(30):
        positions.append(positions[-1] + velocities[-1] * DT + 0.5 * accelerations[k] * DT**2)
        velocities.append(velocities[-1] + accelerations[k] * DT)
    plan = Plan(2, 5, silent - DT, DT, np.array(positions), np.array(velocities), accelerations)
    np.testing.assert_allclose(plan.sample(silent)[0], p, atol=1e-9)
    report = DroneReport(2, 5, silent + 0.8, p, v, np.zeros(3), True, "offboard", flown=plan)
    obstacles = silent_braking(report, ENVELOPE, silent, silent + 1.1, 30, DT)
    points = np.array([o.positions[0] for o in obstacles])
    gap = np.linalg.norm(truth[:, None] - points[None], axis=-1).min(axis=1)
    assert gap.max() <= TOLERANCE, gap.max()
