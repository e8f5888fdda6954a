"""The flight area as rows of a drone's prediction QP (planner/admm/prediction.py): its floor,
ceiling, fence and speed limits, the braking tail from every step, and its corridor.

Every row reads one step k = 1..N of the prediction,

    n_p' p(k) + n_v' v(k) <= b(k),

linear in the inputs u through the exact zero-order-hold rollout (whatever model the objective
uses: the plan is flown on the exact one):

- the area (planner/world.py, n'p <= b): n_p = n, with the bulge of a step between its samples,
  |n|_1 a T^2 / 8, taken off b;
- braking to rest from step k at max_acc per axis (what a committed plan does after its replan,
  and every shorter commitment, planner/safety/candidates.py) stays inside: along an axis-aligned
  normal the stop takes w^2 / (2 a) + a T^2 / 8 more, w = n'v, and w^2 is bounded by the chords
  of a piecewise-linear interpolation (one row per chord: max of chords >= w^2 on [0, v_max]);
  along a fence edge at an angle, the per-axis stops are bounded the same way axis by axis, one
  row per combination of chords;
- speed: v_z <= max_speed_up, -v_z <= max_speed_down, and the horizontal velocity inside the
  regular 16-gon inscribed in the circle of radius max_speed_horizontal (a braking tail only
  shrinks each axis's speed, and the 16-gon is symmetric in each axis, so the tail stays in);
- the corridor: an octagonal prism of half-width `corridor` around the drone's leg (from the
  last target, or its start, to its current target), its ends capped and chamfered round the
  capsule of that radius, grown to hold the drone where it is: no step-away, escape or ADMM
  iterate leaves it (planner/agents/agent.py).

A row that cannot be met (a state already beyond it) is relaxed to what full effort away from it
achieves at each step, so the rows always admit the full push away. `violations` checks a
prediction against the rows, and `solve_with_rows` solves the QP with them exactly
(planner/admm/area_solve.py).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.admm.model import DoubleIntegrator
from planner.config import PlannerConfig
from planner.world import World

Array = npt.NDArray[np.float64]

AXIS_CHORDS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
"""[m/s] Nodes of the braking chords along axis-aligned normals without a speed limit (with
one, they are scaled to end at it): the stop w^2 / (2 a) is overestimated by at most
(w_{i+1} - w_i)^2 / (8 a) between nodes, 3 cm below 1 m/s at 1 m/s^2."""
OBLIQUE_CHORDS = (0.0, 1.5, 4.0)
"""[m/s] The same for a fence edge at an angle (rows per edge: the chords' count squared)."""
HORIZONTAL_FACES = 16
"""Faces of the polygon that stands in for the horizontal speed circle."""
CORRIDOR_FACES = 8
"""Side faces of the corridor's prism, plus its two end caps and eight chamfers at each end:
every face touches the capsule of the half-width round the leg, and no vertex is further than
1.17 half-widths from it."""
RELAX = 1e-3
"""[m] A row beyond reach is relaxed to this above what full effort achieves."""
FEASIBILITY = 1e-7
"""[m] A row counts as violated beyond this."""
AREA, CORRIDOR, HALF_SPACES = 0, 1, 2
"""The ranks of the rows (`AreaRows.rank`)."""


@dataclass(frozen=True)
class AreaRows:
    """One drone's rows for one round: n_p(k)' p(k) + n_v(k)' v(k) <= bound(k), k = 1..N.

    Attributes:
        n_p, n_v: (F, N, 3) per family of rows and step.
        bound: (F, N) [m] per step (inf: no row), relaxed to what is reachable.
        const: (F, N) the initial state's part of each row's left-hand side.
        rank: (F,) what each family is: AREA (the world: floor, ceiling, fence, speeds),
            CORRIDOR, HALF_SPACES (the coordination's own constraints); when the rows cannot
            all be met, the higher ranks are dropped first.
        Px, Pu, Vx, Vu: The exact rollout's matrices (planner/admm/model.py).
    """

    n_p: Array
    n_v: Array
    bound: Array
    const: Array
    rank: npt.NDArray[np.int64]
    Px: Array
    Pu: Array
    Vx: Array
    Vu: Array

    @property
    def count(self) -> int:
        return int(np.isfinite(self.bound).sum())

    @functools.cached_property
    def rows_u(self) -> Array:
        """(F, N, 3, N) each row's coefficients on the inputs u (axis, step): the rows are
        C u <= d (built only when a prediction breaks a row)."""
        return np.asarray(self.n_p[:, :, :, None] * self.Pu[None, :, None, :]
                          + self.n_v[:, :, :, None] * self.Vu[None, :, None, :])

    def const_p(self, x0: Array) -> Array:
        """The exact rollout's positions p(1..N) (N, 3) with no input, from x0 = [p0, v0]."""
        return np.asarray(self.Px @ x0)

    def const_v(self, x0: Array) -> Array:
        """The same for the velocities."""
        return np.asarray(self.Vx @ x0)

    @property
    def d(self) -> Array:
        """(F, N) the rows' right-hand side on u."""
        return np.asarray(self.bound - self.const)

    @functools.cached_property
    def _stacked(self) -> tuple[Array, npt.NDArray[np.bool_], Array, Array,
                                npt.NDArray[np.intp]]:
        """For `excess`: which families have one normal for every step, their (n_p | n_v)
        (Fc, 6), the others' (Fv, N, 6), and each row's allowed excess (F, 1) [m]."""
        W = np.concatenate([self.n_p, self.n_v], axis=-1)
        constant = (W == W[:, :1]).all(axis=(1, 2))
        limit = np.where(self.rank == AREA, FEASIBILITY,
                         np.where(self.rank == CORRIDOR, SOFT[CORRIDOR], SOFT[HALF_SPACES]))
        limit = limit[:, None]
        return (np.asarray(limit), np.asarray(constant, bool), W[constant, 0], W[~constant],
                np.flatnonzero(constant))

    @functools.cached_property
    def constant_rows(self) -> tuple[Array, Array, Array]:
        """The families with one normal for every step, as `batch_violations` stacks them
        for one drone: (n_p | n_v) (1, Fc, 6), bound (1, Fc, N) and allowed excess
        (1, Fc, 1)."""
        lim, _, Wc, _, index = self._stacked
        return (np.ascontiguousarray(Wc[None]), np.ascontiguousarray(self.bound[index][None]),
                np.ascontiguousarray(lim[index][None]))

    def excess(self, positions: Array, velocities: Array) -> Array:
        """How far (F, N) [m] a prediction (p, v (N + 1, 3)) goes beyond each row."""
        _, constant, Wc, Wv, _ = self._stacked
        x = np.concatenate([positions[1:], velocities[1:]], axis=-1)  # (N, 6)
        if not Wv.shape[0]:  # one matrix product for the area's and corridor's rows
            return np.asarray(Wc @ x.T - self.bound)
        values = np.empty(self.bound.shape)
        values[constant] = Wc @ x.T
        values[~constant] = np.einsum("fkd,kd->fk", Wv, x)
        return np.asarray(values - self.bound)


@functools.lru_cache(maxsize=16)
def _exact(dt: float, n: int) -> tuple[Array, Array, Array, Array]:
    return DoubleIntegrator(dt, exact=True).rollout_matrices(n)


def _chords(nodes: tuple[float, ...], top: float) -> list[tuple[float, float]]:
    """(slope, intercept) of the chords of w^2 between consecutive nodes (scaled to end at
    `top` when it is finite): w^2 <= slope w - intercept on [node_i, node_i+1]."""
    ws = np.asarray(nodes) * (top / nodes[-1] if math.isfinite(top) else 1.0)
    return [(float(a + b), float(a * b)) for a, b in zip(ws[:-1], ws[1:])]


Families = tuple[Array, Array, Array, npt.NDArray[np.int64]]


def _families(world: World, cfg: PlannerConfig, leg: tuple[Array, Array] | None,
              corridor: float) -> Families:
    """The families of rows before relaxation (`_built`), the world's once per world and
    settings, a corridor's once per leg (building them was a third of a round's own cost)."""
    parts = [_world_families(world, cfg)]
    if leg is not None and corridor > 0:
        start, end = (tuple(float(x) for x in np.asarray(a, float)) for a in leg)
        parts.append(_corridor_families(start, end, corridor, cfg))
    return tuple(np.concatenate([part[k] for part in parts])  # type: ignore[return-value]
                 for k in range(4))


@functools.lru_cache(maxsize=64)
def _world_families(world: World, cfg: PlannerConfig) -> Families:
    return _built(world, cfg, None, 0.0)


@functools.lru_cache(maxsize=4096)
def _corridor_families(start: tuple[float, ...], end: tuple[float, ...], corridor: float,
                       cfg: PlannerConfig) -> Families:
    return _built(World(), cfg, (np.array(start), np.array(end)), corridor)


def _built(world: World, cfg: PlannerConfig, leg: tuple[Array, Array] | None,
           corridor: float) -> Families:
    """The families of rows before relaxation: n_p, n_v (F, 3), b (F,) [m] or [m/s], and
    their ranks (F,)."""
    a, T = cfg.max_acc, cfg.dt
    n_p: list[Array] = []
    n_v: list[Array] = []
    b: list[float] = []
    ranks: list[int] = []
    rank = AREA

    def add(p: Array, v: Array, bound: float) -> None:
        n_p.append(np.asarray(p, float))
        n_v.append(np.asarray(v, float))
        b.append(float(bound))
        ranks.append(rank)

    normals, offsets = world.half_spaces()
    bulge = a * T * T / 8.0
    for n, off in zip(normals, offsets):
        add(n, np.zeros(3), off - np.abs(n).sum() * bulge)
        axis = np.flatnonzero(np.abs(n) > 1e-12)
        if axis.size == 1:  # along an axis: the stop is exact per axis
            k = int(axis[0])
            if k == 2:
                top = world.max_speed_down if n[2] < 0 else world.max_speed_up
            else:
                top = world.max_speed_horizontal
            for slope, cut in _chords(AXIS_CHORDS, top):
                add(n, n * slope / (2 * a), off - bulge + cut / (2 * a))
        else:  # a fence edge at an angle: per-axis stops, chords combined axis by axis
            chords = [(0.0, 0.0), *_chords(OBLIQUE_CHORDS, world.max_speed_horizontal)]
            for cx in chords:
                for cy in chords:
                    if cx == (0.0, 0.0) and cy == (0.0, 0.0):
                        continue
                    v = np.array([n[0] * cx[0], n[1] * cy[0], 0.0]) / (2 * a)
                    extra = (abs(n[0]) * cx[1] + abs(n[1]) * cy[1]) / (2 * a)
                    add(n, v, off - bulge * np.abs(n).sum() + extra)
    zero = np.zeros(3)
    if math.isfinite(world.max_speed_up):
        add(zero, np.array([0.0, 0.0, 1.0]), world.max_speed_up)
    if math.isfinite(world.max_speed_down):
        add(zero, np.array([0.0, 0.0, -1.0]), world.max_speed_down)
    if math.isfinite(world.max_speed_horizontal):
        apothem = world.max_speed_horizontal * math.cos(math.pi / HORIZONTAL_FACES)
        for f in range(HORIZONTAL_FACES):
            angle = 2.0 * math.pi * f / HORIZONTAL_FACES
            add(zero, np.array([math.cos(angle), math.sin(angle), 0.0]), apothem)
    if leg is not None and corridor > 0:
        rank = CORRIDOR
        start, end = (np.asarray(x, float) for x in leg)
        axis_vec = end - start
        length = float(np.linalg.norm(axis_vec))
        e = axis_vec / length if length > 1e-9 else np.array([1.0, 0.0, 0.0])
        up = np.array([0.0, 0.0, 1.0]) if abs(e[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
        u1 = np.cross(up, e)
        u1 /= np.linalg.norm(u1)
        u2 = np.cross(e, u1)
        add(-e, zero, corridor - e @ start)
        add(e, zero, corridor + e @ end)
        sides = [math.cos(2.0 * math.pi * f / CORRIDOR_FACES) * u1
                 + math.sin(2.0 * math.pi * f / CORRIDOR_FACES) * u2
                 for f in range(CORRIDOR_FACES)]
        for d in sides:
            add(d, zero, corridor + d @ start)
            # the ends' chamfers, tangent to the sphere of the half-width round each end
            for sign, point in ((-1.0, start), (1.0, end)):
                c = (sign * e + d) / math.sqrt(2.0)
                add(c, zero, corridor + c @ point)
    if not b:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int64)
    return np.stack(n_p), np.stack(n_v), np.asarray(b), np.asarray(ranks, np.int64)


def corridor_width(corridor: float, p0: Array, leg: tuple[Array, Array]) -> float:
    """The corridor's half-width [m] for a leg that starts with the drone at p0: `corridor`,
    grown to hold the drone (with 5 cm to spare) when it is outside (a timed-out waypoint);
    fixed for the leg, so that nothing ratchets it wider."""
    start, end = (np.asarray(x, float) for x in leg)
    e = end - start
    s = float(np.clip((p0 - start) @ e / max(float(e @ e), 1e-18), 0.0, 1.0))
    off = float(np.linalg.norm(p0 - (start + s * e)))
    return max(corridor, off + 0.05)


def area_rows(
    cfg: PlannerConfig, world: World, p0: Array, v0: Array,
    leg: tuple[Array, Array] | None = None, corridor: float = 0.0,
) -> AreaRows | None:
    """The rows of a drone at (p0 [m], v0 [m/s]) in `world`, with its corridor around `leg`
    (half-width `corridor` [m], `corridor_width`; 0: none); None when there are none."""
    n_p, n_v, b, ranks = _families(world, cfg, leg, corridor)
    if not b.size:
        return None
    n = cfg.horizon
    return rows_of(cfg, p0, v0, np.repeat(n_p[:, None], n, axis=1),
                   np.repeat(n_v[:, None], n, axis=1), np.repeat(b[:, None], n, axis=1), ranks)


def rows_of(cfg: PlannerConfig, p0: Array, v0: Array, n_p: Array, n_v: Array,
            b: Array, rank: npt.NDArray[np.int64]) -> AreaRows | None:
    """Rows n_p(k)' p(k) + n_v(k)' v(k) <= b(k) of a drone at (p0 [m], v0 [m/s]): n_p, n_v
    (F, N, 3), b (F, N), of ranks `rank` (F,); each relaxed to what full effort away from it
    reaches, and left out where it can never be active (None when none is left)."""
    n = cfg.horizon
    Px, Pu, Vx, Vu = _exact(cfg.dt, n)
    x0 = np.vstack([p0, v0])  # (2, 3)
    p_free = Px @ x0  # (N, 3): the state's part of p(k), v(k)
    v_free = Vx @ x0
    const = np.einsum("fkd,kd->fk", n_p, p_free) + np.einsum("fkd,kd->fk", n_v, v_free)
    # Full effort: each input's coefficient is n_p,a Pu + n_v,a Vu (the same sign per axis).
    pu_sum, vu_sum = Pu.sum(axis=1), Vu.sum(axis=1)  # (N,)
    reach = cfg.max_acc * (np.abs(n_p).sum(axis=2) * pu_sum[None]
                           + np.abs(n_v).sum(axis=2) * vu_sum[None])
    lowest = const - reach
    highest = const + reach
    bound = np.maximum(b, lowest + RELAX)
    live = highest > bound - FEASIBILITY  # rows that can ever be active
    keep = live.any(axis=1)
    if not keep.any():
        return None
    bound = np.where(live, bound, np.inf)
    return AreaRows(n_p[keep], n_v[keep], bound[keep], const[keep], rank[keep], Px, Pu, Vx, Vu)


def joined(a: AreaRows | None, b: AreaRows | None) -> AreaRows | None:
    """The rows of both (of one drone and round)."""
    if a is None or b is None:
        return a if b is None else b
    return AreaRows(np.concatenate([a.n_p, b.n_p]), np.concatenate([a.n_v, b.n_v]),
                    np.concatenate([a.bound, b.bound]), np.concatenate([a.const, b.const]),
                    np.concatenate([a.rank, b.rank]), a.Px, a.Pu, a.Vx, a.Vu)


def half_space_rows(cfg: PlannerConfig, p0: Array, v0: Array, eta: Array, o: Array,
                    delta: Array) -> AreaRows | None:
    """The coordination step's own constraints eta(k)' (p(k) - o(k)) >= delta(k) (eta, o
    (Q, N, 3), delta (Q, N): planes of the drones not talked to, obstacles, lost vehicles,
    planner/safety/constraints.py) as rows of the prediction too, so that its plan keeps them
    exactly at the samples (the ADMM's gap cost the plan its certificate: a silent drone's
    plane cut it short in 61 of 70 shortened rounds of an 11-drone line reversal), with the
    bulge of a step between its samples (its own and the plane's mid-motion's), a T^2 / 4
    |eta|_1, to spare."""
    if not eta.shape[0]:
        return None
    bulge = cfg.max_acc * cfg.dt * cfg.dt / 4.0 * np.abs(eta).sum(axis=-1)
    bound = -(np.sum(eta * o, axis=-1) + delta) - bulge
    return rows_of(cfg, p0, v0, -eta, np.zeros_like(eta), bound,
                   np.full(eta.shape[0], HALF_SPACES, np.int64))


SOFT = {CORRIDOR: 0.05, HALF_SPACES: 0.005}
"""[m] How far a prediction may go beyond a corridor or half-space row before the exact solve
is called for (the area's rows: FEASIBILITY): those rows only help the ADMM along (the corridor
bounds fly-aways, 5 cm more is none; the certificate judges the plan against the planes), and
an iterate pressing against them went beyond by a few millimetres in most of the 1149 exact
solves of six rounds of sphere24."""
