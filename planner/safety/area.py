"""The certificate's look at the flight area (planner/world.py): how far a plan stays inside
the area, outside the obstacles and within the speed limits, in continuous time.

Over step k a motion is x(s) = p + v s + a s^2 / 2, s in [0, T], so the gap to a half-space
n'x <= b is a quadratic in s whose minimum is at an end or at its vertex: exact (floor, ceiling,
fence). An obstacle O is convex: for any unit n, n'x - h_O(n) is at most x's distance from O
(h_O its support function), so the smallest of n'x(s) - h_O(n) over the step, for a fixed n, is
a lower bound of the arc's distance from O; the best of three normals (from the obstacle to the
step's start, middle and end) is taken. An arc that crosses a thin obstacle between two samples
has points behind every such plane and fails. Speeds are checked at the samples (velocity is
linear over a step, and the limits are convex).

`world_parts` gives each of several motions three margins: the area's (the smallest gap [m]),
the obstacles' (the smallest distance beyond their margins [m]) and the speed limits' (the
smallest slack [m/s] times T, the distance the excess covers in a step), >= 0 each when kept.
A plan is certified for the area when each of its three is at least the committed tail's, or 0
(`AreaCheck`): on the planned plant the committed plans keep all three, so every flown plan
does; a vehicle that a tracking error put outside flies its committed plan back in rather than
a plan that goes further out (and an excess of one kind never excuses another).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from planner.safety.commitment import Stack
from planner.safety.continuous import CERTIFICATE_TOLERANCE
from planner.world import World

Array = npt.NDArray[np.float64]

_EPS = 1e-12

OBSTACLE_REACH = 1.0
"""[m] Motions whose samples all stay further than this beyond an obstacle's margin, less
their largest step, are not looked at against it."""


def quadratic_min(g0: Array, g1: Array, g2: Array, dt: float) -> Array:
    """min over s in [0, dt] of g0 + g1 s + g2 s^2 / 2, elementwise."""
    end = g0 + g1 * dt + 0.5 * g2 * dt * dt
    s = np.where(g2 > _EPS, np.clip(-g1 / np.where(g2 > _EPS, g2, 1.0), 0.0, dt), 0.0)
    vertex = g0 + g1 * s + 0.5 * g2 * s * s
    return np.asarray(np.minimum(np.minimum(g0, end), vertex))


def _unit(x: Array) -> Array:
    n = np.sqrt(np.sum(x * x, axis=-1, keepdims=True))
    return np.asarray(x / np.maximum(n, 1e-12))


def world_margins(world: World, X: Stack, dt: float) -> Array:
    """The smallest of the three `world_parts` (V,) [m] of V stacked motions."""
    return np.asarray(world_parts(world, X, dt).min(axis=1))


def world_parts(world: World, X: Stack, dt: float) -> Array:
    """The area's, the obstacles' and the speed limits' margins (V, 3) [m] of V stacked
    motions (module docstring); inf where nothing bounds them."""
    P, Vel, A = X
    parts = np.full((P.shape[0], 3), math.inf)
    out = parts[:, 0]
    p0, v0 = P[:, :-1], Vel[:, :-1]
    normals, offsets = world.half_spaces()
    if offsets.size:
        g0 = offsets - p0 @ normals.T  # (V, L, H)
        g1 = -(v0 @ normals.T)
        g2 = -(A @ normals.T)
        out[:] = np.minimum(out, quadratic_min(g0, g1, g2, dt).min(axis=(1, 2)))
    out = parts[:, 1]
    if world.obstacles:
        travel = np.sqrt(np.sum(v0 * v0, axis=-1)) * dt + 0.5 * np.sqrt(
            np.sum(A * A, axis=-1)) * dt * dt  # (V, L)
        mid = p0 + v0 * (0.5 * dt) + A * (0.125 * dt * dt)
        for ob in world.obstacles:
            clear = ob.distance(P) - ob.margin  # (V, L + 1)
            if (clear[:, :-1] - travel > OBSTACLE_REACH).all():
                continue
            best = np.full(p0.shape[:2], -math.inf)
            for points in (p0, mid, P[:, 1:]):
                n = _unit(ob.outward(points))
                h = ob.support(n)
                g0 = np.sum(n * p0, axis=-1) - h - ob.margin
                g1 = np.sum(n * v0, axis=-1)
                g2 = np.sum(n * A, axis=-1)
                best = np.maximum(best, quadratic_min(g0, g1, g2, dt))
            out[:] = np.minimum(out, best.min(axis=1))
    if world.limits_speed:
        slack = np.full(Vel.shape[:2], math.inf)
        if math.isfinite(world.max_speed_horizontal):
            slack = np.minimum(slack, world.max_speed_horizontal
                               - np.sqrt(Vel[..., 0] ** 2 + Vel[..., 1] ** 2))
        slack = np.minimum(slack, world.max_speed_up - Vel[..., 2])
        slack = np.minimum(slack, world.max_speed_down + Vel[..., 2])
        parts[:, 2] = slack.min(axis=1) * dt
    return parts


class AreaCheck:
    """One drone's area term of the certificate for one round: plans against the world, each
    allowed what its committed tail already has (never less than inside)."""

    def __init__(self, world: World, dt: float) -> None:
        self.world = world
        self.dt = dt
        self.active = world.bounded
        self._tail: tuple[int, Array] | None = None

    def allowance(self, tail: Stack) -> Array:
        """(3,) [m] How far the committed tail is outside, by kind (<= 0), once per length."""
        length = int(tail[2].shape[1])
        if self._tail is None or self._tail[0] != length:
            part = world_parts(self.world, tail, self.dt)[0]
            # within the certificate's tolerance counts as inside: no creep of 1e-6 a round
            self._tail = (length, np.where(part < -CERTIFICATE_TOLERANCE, part, 0.0))
        return self._tail[1]

    def margins(self, X: Stack, tail: Stack) -> Array:
        """The area term (V,) [m] of V stacked plans: >= 0 when each keeps every kind of
        limit as well as the tail does (inside, when the tail is)."""
        parts = world_parts(self.world, X, self.dt) - self.allowance(tail)[None]
        return np.asarray(parts.min(axis=1))
