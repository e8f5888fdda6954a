"""Small known planning problems shared by the planner tests (as qpsolvers' tests/problems.py)."""

from __future__ import annotations

import numpy as np

from planner.config import PlannerConfig
from planner.protocol.plan import ReplanRequest


def request(
    starts: list[list[float]],
    goals: list[list[float]],
    velocities: list[list[float]] | None = None,
    adjacency: np.ndarray | None = None,
    round_id: int = 0,
    t0: float = 0.0,
) -> ReplanRequest:
    """A replan request for drones at rest (unless velocities are given), complete graph."""
    p = np.asarray(starts, float)
    m = p.shape[0]
    v = np.zeros((m, 3)) if velocities is None else np.asarray(velocities, float)
    adj = ~np.eye(m, dtype=bool) if adjacency is None else adjacency
    return ReplanRequest(round_id, t0, p, v, np.asarray(goals, float), adj)


def small_config(**changes: object) -> PlannerConfig:
    """A short horizon so exact reference solves stay small."""
    base = dict(horizon=12, dt=0.1, replan_period=0.5)
    base.update(changes)
    return PlannerConfig(**base)  # type: ignore[arg-type]


# Two drones crossing at right angles: their collision-ignoring paths meet in the middle.
CROSSING = (
    [[0.0, -0.6, 0.0], [-0.6, 0.0, 0.0]],
    [[0.0, 0.6, 0.0], [0.6, 0.0, 0.0]],
)

# Two drones swapping head-on along x (the hard case for linearised constraints).
HEAD_ON = (
    [[-1.0, 0.0, 1.0], [1.0, 0.0, 1.0]],
    [[1.0, 0.0, 1.0], [-1.0, 0.0, 1.0]],
)

# The seed's drones 4 and 5: a vertical swap with x = y = 0.
VERTICAL = (
    [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
    [[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]],
)


def _positions(plan, ts: np.ndarray) -> np.ndarray:
    """A plan's positions (len(ts), 3) at times ts [s]: the zero-order-hold motion between its
    samples, at rest at its last position after its horizon (as it is flown)."""
    tau = np.clip(ts - plan.t0, 0.0, None)
    n = plan.horizon
    k = np.minimum((tau / plan.dt).astype(int), n - 1)
    s = np.minimum(tau - k * plan.dt, plan.dt)[:, None]
    p = plan.positions[k] + plan.velocities[k] * s + 0.5 * plan.accelerations[k] * s * s
    return np.where((tau >= n * plan.dt)[:, None], plan.positions[-1], p)


def sampled_min_distance(plans, t_start: float, t_end: float, rate: float = 1000.0) -> float:
    """Smallest distance [m] between any two of `plans` flown over [t_start, t_end], from
    their motion sampled at `rate` [Hz]: independent of the planner's own certificate, which
    bounds the distance between samples analytically."""
    ts = np.linspace(t_start, t_end, max(2, int(round((t_end - t_start) * rate)) + 1))
    p = np.stack([_positions(plan, ts) for plan in plans], axis=1)  # (K, M, 3)
    return float(_pair_min(p).min())


def _pair_min(p: np.ndarray) -> np.ndarray:
    """Smallest distance of each pair (P,) over samples p (K, M, 3), pairs as pdist's."""
    i, j = np.triu_indices(p.shape[1], 1)
    return np.linalg.norm(p[:, i] - p[:, j], axis=-1).min(axis=0)


def flown_min_distances(flight, rate: float = 1000.0) -> np.ndarray:
    """Smallest distance [m] of each pair (M, M) over an ideal flight (planner.mpc), from
    each round's plans resampled at `rate` [Hz] over the time they were flown."""
    plans = flight.fleet_plans
    m = len(plans[0].plans)
    best = np.full(m * (m - 1) // 2, np.inf)
    t_final = float(flight.t[-1])
    for r, fp in enumerate(plans):
        # A round is flown from its t0 to the next round's.
        start = _round_start(fp)
        end = _round_start(plans[r + 1]) if r + 1 < len(plans) else t_final
        ts = np.linspace(start, end, max(2, int(round((end - start) * rate)) + 1))
        p = np.stack([_positions(plan, ts) for plan in fp.plans], axis=1)
        best = np.minimum(best, _pair_min(p))
    out = np.full((m, m), np.inf)
    i, j = np.triu_indices(m, 1)
    out[i, j] = out[j, i] = best
    return out


def _round_start(fp) -> float:
    """A round's plans start at its request's t0 (a tail may be timed a little earlier)."""
    return max(p.t0 for p in fp.plans if p is not None)


def committed_violations(
    fleet_plans, starts: np.ndarray, min_separation: float, rate: float = 1000.0,
    tol: float = 1e-6,
) -> list[tuple[int, int, int, float]]:
    """Where a plan flown as the round's new plan (candidate "full" or "short", so one the
    certificate passed) comes closer to another drone's committed plan than the pair's
    floor: (round, drone, other drone, distance [m]) for each, none when every such plan
    was rightly certified. The certificate's first condition, checked on the plans'
    motion sampled at `rate` [Hz], by code that shares none of it.

    A drone's committed plan in round r is the plan it flew in round r - 1 (in round 0: at
    rest at its start, `starts` (M, 3) [m]), at rest after its horizon; the pair's floor is
    `min_separation`, or less when the two committed plans come closer (a close start).
    """
    out = []
    previous: list = [None] * len(starts)
    for r, fp in enumerate(fleet_plans):
        t0 = _round_start(fp)
        flying = [p for p in fp.plans if p is not None]
        ends = [p.t_end for p in flying] + [p.t_end for p in previous if p is not None]
        ts = np.linspace(t0, max(ends), max(2, int(round((max(ends) - t0) * rate)) + 1))
        committed = np.stack([
            np.broadcast_to(starts[j], (ts.size, 3)) if p is None else _positions(p, ts)
            for j, p in enumerate(previous)], axis=1)  # (K, M, 3)
        for plan in flying:
            assert np.allclose(plan.velocities[-1], 0.0, atol=1e-6), "a plan not ending at rest"
        for i, plan in enumerate(fp.plans):
            if plan is None or plan.candidate == "tail":
                continue
            own = _positions(plan, ts)
            for j in range(len(starts)):
                if j == i or fp.plans[j] is None:
                    continue
                floor = min(min_separation, float(np.linalg.norm(
                    committed[:, i] - committed[:, j], axis=-1).min()))
                gap = float(np.linalg.norm(own - committed[:, j], axis=-1).min())
                if gap < floor - tol:
                    out.append((r, i, j, gap))
        previous = [p if p is not None else q for p, q in zip(fp.plans, previous)]
    return out
