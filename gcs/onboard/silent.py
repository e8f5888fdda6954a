"""Where a drone whose companion went silent in flight may be: along every path its own
failsafe may have flown it.

A companion killed while its vehicle accelerated (seed_custom, at 3 s) left the vehicle
stopped 1.3 m from where its last report had it: the vehicle had taken over the plan of that
report's round (a report carries the plan flown before its round), held that plan's last
acceleration for its failsafe's delay and braked. A neighbour that planned round the last
reported position flew within 0.33 m of it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

from gcs.onboard.messages import DroneReport
from planner.config import BrakingEnvelope
from planner.protocol.plan import Obstacle, Plan
from planner.safety.braking import nominal

Array = npt.NDArray[np.float64]

SILENT_STEP = 0.1
"""[m] Spacing of the obstacle points along a silent drone's possible braking."""
SWITCH_STEP = 0.1
"""[s] Spacing of the moments at which its setpoints may have stopped."""
PLAN_STEP = 0.02
"""[s] Spacing of the samples of its plans (0.04 m apart at 2 m/s: thinned to `SILENT_STEP`)."""
STOP_TIME = 4.0
"""[s] After its failsafe's delay, long enough for the model to stop from any speed flown."""


def silent_braking(report: DroneReport, envelope: BrakingEnvelope, since: float, until: float,
                   horizon: int, dt: float, round_plan: Plan | None = None) -> list[Obstacle]:
    """Static obstacles about `SILENT_STEP` [m] apart along every motion the silent drone
    may have flown: one of its plans to its end (at rest), or up to a moment in [since,
    until] [s] (from its last report's send to when its next one was due), then its
    failsafe (`braking_paths`). Its
    plans: its last report's, and `round_plan`, the plan its agent put in that report's
    round or later, which it took over at the round's t0 unless it came too late. None of
    either: no obstacles."""
    plans = [p for p in (report.flown, round_plan) if p is not None]
    if not plans:
        return []
    points = [np.asarray(report.position, float)[None, :]]
    for plan in plans:
        for s in np.arange(since, until + 1e-9, SWITCH_STEP):
            p, v, a = plan.sample(float(s))
            # the last setpoint may be the step's before (a plan that braked from 3.0 s,
            # its companion killed then: its vehicle held the acceleration before, and went
            # 0.8 m further than braking from 3.0 s would have)
            before = plan.sample(float(s) - 1e-6)[2]
            for held in (a, before) if np.any(before != a) else (a,):
                points.append(braking_paths(envelope, p, v, held, dt))
    for plan in plans:  # and the plan itself to rest, which a companion cut off from the
        # others flies on (gcs.onboard.onboard_planner); last, so that the thinning keeps the
        # failsafe's points first
        points.append(np.array([plan.sample(float(s))[0] for s in
                                np.arange(since, plan.t_end + PLAN_STEP, PLAN_STEP)]))
    return [Obstacle.constant_velocity(q, np.zeros(3), horizon, dt)
            for q in thin(np.concatenate(points), SILENT_STEP)]


def braking_paths(envelope: BrakingEnvelope, p: Array, v: Array, a: Array, dt: float) -> Array:
    """Points (K, 3) [m] where a vehicle whose setpoints stopped at (p, v, a) goes: the
    model's motion (`planner.safety.braking.nominal`: the last acceleration held for the
    delay, then the stop), and below or above each point of its stop, the way back to the
    altitude it had when its failsafe took over, which PX4's Hold flies back to (the
    simulator's too: a vehicle that stopped 0.6 m low climbed back over 4 s while its
    neighbour planned round where it had stopped)."""
    d = envelope.delay
    tau = np.union1d(np.arange(0.0, d + STOP_TIME, 0.5 * dt), [d])
    path = np.asarray(nominal(envelope, p, v, a, tau), float)
    held = tau <= d
    pb, vb = path[held][-1], v + a * d
    # the stop as if from no acceleration too: Hold's stop point is set by the speed alone
    # (the model's stop from a held deceleration falls up to 0.35 m short of it)
    level = np.asarray(nominal(replace(envelope, delay=0.0), pb, vb, np.zeros(3), tau), float)
    parts = [path, level]
    for q in np.concatenate([path[~held], level]):
        rungs = int(abs(q[2] - pb[2]) / SILENT_STEP) + 1
        parts.append(np.column_stack([np.full(rungs + 1, q[0]), np.full(rungs + 1, q[1]),
                                      np.linspace(q[2], pb[2], rungs + 1)]))
    return np.concatenate(parts)


def thin(points: Array, step: float) -> Array:
    """A subset of `points` (K, 3) with every point within `step` [m] of one kept."""
    tree = cKDTree(points)
    taken = np.zeros(len(points), bool)
    kept = []
    for i in range(len(points)):
        if not taken[i]:
            kept.append(i)
            taken[tree.query_ball_point(points[i], step)] = True
    return points[kept]
