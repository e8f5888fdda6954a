"""A drone's two candidates of a round (planner/safety/certificate.py): the plan it commits to, and
the tail of the plan it committed to before.

The committed plan is the ADMM's plan until the next replan, then braking to rest at the
acceleration bound: a safe stopping plan to fall back on later. What is flown until the next
replan is the ADMM's plan itself. If that plan runs into another drone's committed plan (or a
separating plane), which needs no message to find out, the drone commits to less of it, braking
sooner, rather than fall back to its tail.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import numpy.typing as npt

from planner.admm.model import DoubleIntegrator, brake_inputs
from planner.config import PlannerConfig
from planner.protocol.plan import Plan
from planner.safety.commitment import Motion
from planner.safety.continuous import CERTIFICATE_TOLERANCE
from planner.world import World

Array = npt.NDArray[np.float64]


def braking_after(p0: Array, v0: Array, u: Array, k: int, config: PlannerConfig) -> Motion:
    """The motion from (p0 [m], v0 [m/s]) of inputs u (N, 3) [m/s^2] for k steps, then
    braking to rest at max_acc per axis (exact zero-order hold)."""
    model = DoubleIntegrator(config.dt, exact=True)
    _, v = model.simulate(p0, v0, u[:k]) if k else (None, np.asarray(v0, float)[None])
    u = u.copy()
    u[k:] = brake_inputs(v[-1], config.horizon - k, config.dt, config.max_acc)
    p, v = model.simulate(p0, v0, u)
    return Motion(p, v, u)


def shorter(k: int) -> list[int]:
    """Shorter commitments to try after k steps: three quarters, half, a quarter, none."""
    return sorted({max(0, (k * q) // 4) for q in (3, 2, 1, 0)} - {k}, reverse=True)


SLOWER = (0.75, 0.5, 0.25)
"""Fractions of the plan's own inputs (the rest braking) of the slower commitments tried
before each shorter one: near others a slower plan's failsafe braking reaches less far
(planner/safety/braking.py)."""


def slower(p0: Array, v0: Array, u: Array, k: int, config: PlannerConfig,
           alpha: float) -> Motion:
    """The plan of inputs alpha u + (1 - alpha) b, b braking from v0 at max_acc (both within
    the box, so is the blend), for k steps, then braking to rest: its speed is the plan's and
    the braking's in that proportion."""
    b = brake_inputs(v0, config.horizon, config.dt, config.max_acc)
    return braking_after(p0, v0, alpha * u + (1.0 - alpha) * b, k, config)


def commit(
    p0: Array, v0: Array, u: Array, config: PlannerConfig,
    margin: Callable[[Motion], float] | None,
    margins: Callable[[list[Motion]], Array],
    slowing: bool = False,
) -> tuple[Motion, bool, bool]:
    """The plan to commit to from inputs u, whether it was cut short, and whether it passed:
    the longest of (until the next replan, then `shorter` ones) whose margin (what can be
    certified before any Final is sent: `margin` of one plan, `margins` of the shorter ones
    all at once) is >= 0; the shortest when none is. Without `margin`, the longest. With
    `slowing` (the vehicles' failsafes are modelled), a `slower` plan is tried before each
    shorter one."""
    k = min(config.steps_per_replan, config.horizon)
    plan = braking_after(p0, v0, u, k, config)
    if margin is None:
        return plan, False, True
    if margin(plan) >= -CERTIFICATE_TOLERANCE:
        return plan, False, True
    plans = []
    slow = list(SLOWER) if slowing else []
    for cut in shorter(k):
        if slow:
            plans.append(slower(p0, v0, u, k, config, slow.pop(0)))
        plans.append(braking_after(p0, v0, u, cut, config))
    good = np.flatnonzero(margins(plans) >= -CERTIFICATE_TOLERANCE)
    return plans[int(good[0]) if good.size else -1], True, bool(good.size)


ESCAPE_SPEED = 0.1
"""[m/s] A drone faster than this does not step aside: it is not stuck."""


ESCAPE_BONUS = 0.05
"""[m] Clearance the step to the right is given over the others, so that two drones stuck face
to face, seeing the same room, step apart (each to its own right)."""


def escape_target(
    p0: Array, v0: Array, target: Array, others: Array, config: PlannerConfig,
    world: World | None = None,
) -> Array | None:
    """Where a stuck drone at rest steps to: one planning separation across its way to
    `target`, to its right, left, up or down (about the up axis), whichever leaves the most
    room from the others' committed positions `others` (J, 3) [m], the obstacles and the
    area's bounds (the right wins a tie, by ESCAPE_BONUS: two drones stuck face to face step
    apart). The step is planned by the prediction QP with the area's and the corridor's rows
    (planner/admm/area_rows.py), so it stays inside both however often it repeats. None when
    the drone moves or has no way."""
    if float(np.abs(v0).max()) > ESCAPE_SPEED:
        return None
    way = np.asarray(target, float) - p0
    distance = float(np.linalg.norm(way))
    if distance < 1e-6:
        return None
    heading = way / distance
    right = np.cross([0.0, 0.0, 1.0], heading)
    if float(np.linalg.norm(right)) < 1e-6:  # a vertical way: to the east of it
        right = np.array([0.0, 1.0, 0.0])
    right = right / np.linalg.norm(right)
    up = np.cross(heading, right)
    step = config.planning_separation
    best, best_room = None, -np.inf
    for k, direction in enumerate((right, -right, up, -up)):
        point = p0 + step * direction
        room = _room(point, others, config, world) + (ESCAPE_BONUS if k == 0 else 0.0)
        if room > best_room:
            best, best_room = point, room
    return best


def _room(point: Array, others: Array, config: PlannerConfig, world: World | None) -> float:
    """[m] How far `point` is from the nearest committed position beyond the separation, the
    nearest obstacle beyond its margin, and the area's bounds (capped at 2 separations)."""
    room = 2.0 * config.planning_separation
    if others.size:
        room = min(room, float(np.linalg.norm(others - point, axis=-1).min())
                   - config.planning_separation)
    if world is not None:
        room = min(room, float(world.obstacle_clearance(point)), -float(world.area_excess(point)))
    return room


def tail_plan(
    previous: Plan | None, drone: int, round_id: int, t0: float, p0: Array, v0: Array,
    config: PlannerConfig,
) -> Plan:
    """The committed plan re-timed to t0 [s] (padded by braking), or braking now from
    (p0, v0) when there is none left."""
    if previous is not None and previous.t_end > t0 + 1e-9:
        return previous.shifted(t0, config.max_acc)
    u = brake_inputs(v0, config.horizon, config.dt, config.max_acc)
    p, v = DoubleIntegrator(config.dt, exact=True).simulate(p0, v0, u)
    return Plan(drone, round_id, t0, config.dt, p, v, u, candidate="tail")
