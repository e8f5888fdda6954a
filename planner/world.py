"""The flight area (a scenario's or fleet file's `[world]`): floor, ceiling, geofence, speed
limits and static obstacles, and their geometry. Fleet frame: x north, y east, z up, [m].

The *area* is convex: the half-spaces z >= floor, z <= ceiling and one per fence edge (a convex
polygon in x-y). A plan must keep every drone inside it, outside every obstacle grown by its
margin, and within the speed limits, in continuous time and through its braking tail
(planner/admm/area_rows.py plans so; planner/safety/area.py certifies it).

Obstacles are convex (axis-aligned boxes, vertical cylinders), so each is excluded by any of its
supporting half-spaces: for a unit normal n, every point x with n'x >= h(n) + margin keeps the
margin from it, h being its support function (`support`). The planner keeps each drone on its
side of such a half-space per step, the way it keeps a pair of drones apart.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from planner.exceptions import ConfigurationError

Array = npt.NDArray[np.float64]

DEFAULT_FLOOR_HEIGHT = 0.5
"""[m] The default floor's height above the ground: below it a multirotor is in its own ground
effect and a tracking error of a few decimetres touches the ground."""
FLEET_GROUND = 0.0
"""[m] The ground's z in a fleet file's frame (the vehicles' home: z up from it)."""
SCENARIO_GROUND = -2.0
"""[m] The ground's z in a scenario's frame: `swarm-gcs sim` flies a scenario's origin 2 m
above its simulated ground (gcs/simflight/flight.py, SIM_ALTITUDE)."""
DEFAULT_OBSTACLE_MARGIN = 0.3
"""[m] Distance a drone's centre keeps from an obstacle's surface unless the obstacle says."""
TINY = 1e-6
"""[m] An obstacle's `outward` direction is at least this long (inside, and this near outside)."""
FAR = 1e4
"""[m] Stands in for an unbounded extent (a cylinder without top or bottom) in support
functions, so a normal with a vanishing vertical part gives a finite offset."""


@dataclass(frozen=True)
class BoxObstacle:
    """An axis-aligned box.

    Attributes:
        low, high: Its corners of smallest and largest x, y, z [m].
        margin: Distance [m] a drone's centre keeps from its surface.
    """

    low: tuple[float, float, float]
    high: tuple[float, float, float]
    margin: float = DEFAULT_OBSTACLE_MARGIN

    kind = "box"

    def __post_init__(self) -> None:
        if len(self.low) != 3 or len(self.high) != 3:
            raise ConfigurationError("a box obstacle needs corners [x, y, z] in [m]")
        if not all(math.isfinite(v) for v in (*self.low, *self.high)):
            raise ConfigurationError(f"box obstacle corners must be finite: {self.low}, "
                                     f"{self.high}")
        if not all(a < b for a, b in zip(self.low, self.high)):
            raise ConfigurationError(
                f"box obstacle: min {list(self.low)} must be below max {list(self.high)} on "
                "every axis")
        _check_margin(self.margin)

    def _centre_half(self) -> tuple[Array, Array]:
        lo, hi = np.asarray(self.low, float), np.asarray(self.high, float)
        return 0.5 * (lo + hi), 0.5 * (hi - lo)

    def support(self, n: Array) -> Array:
        """h(n) = max over the box of n'y, for normals n (..., 3)."""
        c, h = self._centre_half()
        return np.asarray(n @ c + np.abs(n) @ h)

    def distance(self, p: Array) -> Array:
        """Signed distance [m] of points (..., 3) from the surface (< 0 inside)."""
        c, h = self._centre_half()
        q = np.abs(np.asarray(p, float) - c) - h
        return np.asarray(np.linalg.norm(np.maximum(q, 0.0), axis=-1)
                          + np.minimum(q.max(axis=-1), 0.0))

    def outward(self, p: Array) -> Array:
        """Direction (..., 3) from the box to points p: p minus its closest point outside, the
        nearest face's normal inside (scaled by the depth, so never zero)."""
        c, h = self._centre_half()
        p = np.asarray(p, float)
        d = p - c
        q = np.abs(d) - h
        outside = np.sign(d) * np.maximum(q, 0.0)
        face = np.argmax(q, axis=-1)
        inside = np.zeros_like(d)
        np.put_along_axis(inside, face[..., None],
                          np.take_along_axis(np.where(d >= 0, 1.0, -1.0), face[..., None], -1)
                          * np.maximum(-np.take_along_axis(q, face[..., None], -1), TINY), -1)
        # within TINY outside, the nearest face's normal too: p minus its closest point may
        # be too small to normalise there (a point 1e-306 below a face: its norm is 0)
        return np.asarray(np.where((q.max(axis=-1) > TINY)[..., None], outside, inside))

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "box", "min": list(self.low), "max": list(self.high),
                "margin": self.margin}


@dataclass(frozen=True)
class CylinderObstacle:
    """A vertical cylinder (a pole, a tree, a mast).

    Attributes:
        centre: Its axis [x, y] [m].
        radius: [m].
        bottom, top: Its lowest and highest z [m] (unbounded by default: from the ground up).
        margin: Distance [m] a drone's centre keeps from its surface.
    """

    centre: tuple[float, float]
    radius: float
    bottom: float = -math.inf
    top: float = math.inf
    margin: float = DEFAULT_OBSTACLE_MARGIN

    kind = "cylinder"

    def __post_init__(self) -> None:
        if len(self.centre) != 2 or not all(math.isfinite(v) for v in self.centre):
            raise ConfigurationError("a cylinder obstacle needs a finite centre [x, y] in [m]")
        if not (math.isfinite(self.radius) and self.radius > 0):
            raise ConfigurationError(f"cylinder radius must be > 0 [m], got {self.radius!r}")
        if not self.bottom < self.top:
            raise ConfigurationError(
                f"cylinder bottom {self.bottom!r} must be below its top {self.top!r}")
        _check_margin(self.margin)

    def _ends(self) -> tuple[float, float]:
        return max(self.bottom, -FAR), min(self.top, FAR)

    def support(self, n: Array) -> Array:
        """h(n) = max over the cylinder of n'y, for normals n (..., 3)."""
        n = np.asarray(n, float)
        c = np.asarray(self.centre, float)
        lo, hi = self._ends()
        horizontal = np.sqrt(n[..., 0] ** 2 + n[..., 1] ** 2)
        return np.asarray(n[..., :2] @ c + self.radius * horizontal
                          + np.maximum(n[..., 2] * hi, n[..., 2] * lo))

    def _parts(self, p: Array) -> tuple[Array, Array, Array, Array]:
        p = np.asarray(p, float)
        lo, hi = self._ends()
        rel = p[..., :2] - np.asarray(self.centre, float)
        r = np.sqrt(rel[..., 0] ** 2 + rel[..., 1] ** 2)
        radial = r - self.radius
        vertical = np.maximum(lo - p[..., 2], p[..., 2] - hi)
        return rel, r, radial, vertical

    def distance(self, p: Array) -> Array:
        """Signed distance [m] of points (..., 3) from the surface (< 0 inside)."""
        _, _, radial, vertical = self._parts(p)
        q = np.stack([radial, vertical], axis=-1)
        return np.asarray(np.linalg.norm(np.maximum(q, 0.0), axis=-1)
                          + np.minimum(q.max(axis=-1), 0.0))

    def outward(self, p: Array) -> Array:
        """Direction (..., 3) from the cylinder to points p (as `BoxObstacle.outward`)."""
        p = np.asarray(p, float)
        lo, hi = self._ends()
        rel, r, radial, vertical = self._parts(p)
        unit = np.where(r[..., None] > 1e-9, rel / np.maximum(r, 1e-9)[..., None],
                        np.array([1.0, 0.0]))
        up = np.where(p[..., 2] > 0.5 * (lo + hi), 1.0, -1.0)
        out = np.zeros(p.shape)
        out[..., :2] = unit * np.maximum(radial, 0.0)[..., None]
        out[..., 2] = up * np.maximum(vertical, 0.0)
        inside = (radial <= TINY) & (vertical <= TINY)  # (or too near outside to normalise)
        # inside: out through the nearer of the side and the end
        side = radial >= vertical
        depth = np.maximum(-np.maximum(radial, vertical), TINY)
        inside_dir = np.zeros(p.shape)
        inside_dir[..., :2] = np.where(side[..., None], unit * depth[..., None], 0.0)
        inside_dir[..., 2] = np.where(side, 0.0, up * depth)
        return np.asarray(np.where(inside[..., None], inside_dir, out))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": "cylinder", "centre": list(self.centre),
                               "radius": self.radius, "margin": self.margin}
        if math.isfinite(self.bottom):
            out["bottom"] = self.bottom
        if math.isfinite(self.top):
            out["top"] = self.top
        return out


StaticObstacle = BoxObstacle | CylinderObstacle


def _check_margin(margin: float) -> None:
    if not (math.isfinite(margin) and margin >= 0):
        raise ConfigurationError(f"obstacle margin must be >= 0 [m], got {margin!r}")


def convex_polygon(points: Sequence[Sequence[float]]) -> tuple[tuple[float, float], ...]:
    """The vertices of a convex polygon in x-y [m], counter-clockwise.

    Raises:
        ConfigurationError: fewer than 3 vertices, not finite, not convex, or no area.
    """
    poly = np.asarray(points, float)
    if poly.ndim != 2 or poly.shape[0] < 3 or poly.shape[1] != 2:
        raise ConfigurationError("a fence needs at least 3 vertices [x, y] in [m]")
    if not np.isfinite(poly).all():
        raise ConfigurationError("fence vertices must be finite")
    area = 0.5 * float(np.sum(poly[:, 0] * np.roll(poly[:, 1], -1)
                              - np.roll(poly[:, 0], -1) * poly[:, 1]))
    if abs(area) < 1e-9:
        raise ConfigurationError("the fence encloses no area")
    if area < 0:
        poly = poly[::-1]
    edge = np.roll(poly, -1, axis=0) - poly
    turn = edge[:, 0] * np.roll(edge, -1, axis=0)[:, 1] - edge[:, 1] * np.roll(edge, -1,
                                                                              axis=0)[:, 0]
    if (turn < -1e-12).any() or (np.linalg.norm(edge, axis=1) < 1e-9).any():
        raise ConfigurationError(
            "the fence must be a convex polygon with distinct vertices, in order around it")
    return tuple((float(x), float(y)) for x, y in poly)


@dataclass(frozen=True)
class World:
    """The flight area and what is in it (see the module docstring).

    Attributes:
        floor: Lowest z [m] any plan may use (-inf: none).
        ceiling: Highest z [m] (inf: none).
        fence: A convex polygon in x-y [m], counter-clockwise (empty: none).
        max_speed_horizontal: Largest horizontal speed |v_xy| [m/s] (inf: none), as PX4's
            MPC_XY_VEL_MAX and ArduPilot's WPNAV_SPEED limit it.
        max_speed_up, max_speed_down: Largest climb and descent rates [m/s] (MPC_Z_VEL_MAX_UP
            and _DN; WPNAV_SPEED_UP and _DN).
        obstacles: Static obstacles.
    """

    floor: float = -math.inf
    ceiling: float = math.inf
    fence: tuple[tuple[float, float], ...] = ()
    max_speed_horizontal: float = math.inf
    max_speed_up: float = math.inf
    max_speed_down: float = math.inf
    obstacles: tuple[StaticObstacle, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        if math.isnan(self.floor) or math.isnan(self.ceiling) or not self.floor < self.ceiling:
            raise ConfigurationError(
                f"floor {self.floor!r} must be below ceiling {self.ceiling!r} [m]")
        for name in ("max_speed_horizontal", "max_speed_up", "max_speed_down"):
            value = getattr(self, name)
            if math.isnan(value) or value <= 0:
                raise ConfigurationError(f"{name} must be > 0 [m/s], got {value!r}")
        if self.fence:
            object.__setattr__(self, "fence", convex_polygon(self.fence))

    # ---------------------------------------------------------------------- the area
    @property
    def limits_speed(self) -> bool:
        return any(math.isfinite(v) for v in
                   (self.max_speed_horizontal, self.max_speed_up, self.max_speed_down))

    @property
    def bounded(self) -> bool:
        """Whether anything limits a plan at all."""
        return bool(math.isfinite(self.floor) or math.isfinite(self.ceiling) or self.fence
                    or self.limits_speed or self.obstacles)

    def half_spaces(self) -> tuple[Array, Array]:
        """The area as n'p <= b: outward unit normals (H, 3) and offsets b (H,) [m]: the floor,
        the ceiling, then one per fence edge."""
        normals: list[list[float]] = []
        offsets: list[float] = []
        if math.isfinite(self.floor):
            normals.append([0.0, 0.0, -1.0])
            offsets.append(-self.floor)
        if math.isfinite(self.ceiling):
            normals.append([0.0, 0.0, 1.0])
            offsets.append(self.ceiling)
        if self.fence:
            poly = np.asarray(self.fence, float)
            edge = np.roll(poly, -1, axis=0) - poly
            out = np.column_stack([edge[:, 1], -edge[:, 0]])
            out /= np.linalg.norm(out, axis=1)[:, None]
            for n, a in zip(out, poly):
                normals.append([float(n[0]), float(n[1]), 0.0])
                offsets.append(float(n @ a))
        return np.asarray(normals, float).reshape(-1, 3), np.asarray(offsets, float)

    def area_excess(self, p: npt.ArrayLike) -> Array:
        """How far [m] points (..., 3) lie outside the area (<= 0 inside; -inf unbounded)."""
        p = np.asarray(p, float)
        normals, offsets = self.half_spaces()
        if not len(offsets):
            return np.full(p.shape[:-1], -math.inf)
        return np.asarray((p @ normals.T - offsets).max(axis=-1))

    def obstacle_clearance(self, p: npt.ArrayLike) -> Array:
        """Distance [m] of points (..., 3) from the nearest obstacle grown by its margin
        (< 0 within a margin; inf without obstacles)."""
        p = np.asarray(p, float)
        out = np.full(p.shape[:-1], math.inf)
        for ob in self.obstacles:
            out = np.minimum(out, ob.distance(p) - ob.margin)
        return out

    def refusal(self, point: npt.ArrayLike) -> str | None:
        """Why a drone may not be at `point` [m] (a start, goal or waypoint), or None."""
        p = np.asarray(point, float)
        z = float(p[2])
        if z < self.floor:
            return f"a point at or above the floor (z >= {self.floor:g} m; z = {z:g})"
        if z > self.ceiling:
            return f"a point at or below the ceiling (z <= {self.ceiling:g} m; z = {z:g})"
        if self.fence and float(self.area_excess(p)) > 1e-9:
            return f"a point inside the fence (it is {float(self.area_excess(p)):.3f} m outside)"
        for k, ob in enumerate(self.obstacles):
            d = float(ob.distance(p))
            if d < ob.margin:
                return (f"a point outside world.obstacles[{k}] grown by its margin "
                        f"{ob.margin:g} m (it is {d:.3f} m from its surface)")
        return None

    def shrunk(self, margin: float) -> World:
        """This world with `margin` [m] more room kept everywhere (the station's tracking
        margin): floor up, ceiling down, fence in, obstacles' margins out."""
        if margin <= 0:
            return self
        fence = self.fence
        if fence:
            normals, offsets = self.half_spaces()
            k = len(offsets) - len(fence)
            n2, b = normals[k:, :2], offsets[k:] - margin
            # vertex i lies on edges i-1 and i
            verts: list[tuple[float, float]] = []
            for i in range(len(fence)):
                A = np.stack([n2[i - 1], n2[i]])
                x, y = np.linalg.solve(A, np.array([b[i - 1], b[i]]))
                verts.append((float(x), float(y)))
            poly, before = np.asarray(verts), np.asarray(fence)
            kept = np.sum((np.roll(poly, -1, axis=0) - poly)
                          * (np.roll(before, -1, axis=0) - before), axis=1)
            try:
                if (kept <= 1e-9).any():  # an edge turned round: the margin eats the fence
                    raise ConfigurationError("an edge vanished")
                fence = convex_polygon(verts)
            except ConfigurationError as e:
                raise ConfigurationError(
                    f"the fence is too small to keep a margin of {margin:g} m inside it") from e
        floor, ceiling = self.floor + margin, self.ceiling - margin
        if not floor < ceiling:
            raise ConfigurationError(
                f"floor and ceiling are too close to keep a margin of {margin:g} m")
        return replace(self, floor=floor, ceiling=ceiling, fence=fence,
                       obstacles=tuple(replace(ob, margin=ob.margin + margin)
                                       for ob in self.obstacles))

    # ---------------------------------------------------------------------- the wire
    def to_dict(self) -> dict[str, Any]:
        """A JSON-safe dict of the set values (`from_dict` reads it back)."""
        out: dict[str, Any] = {}
        for name in ("floor", "ceiling", "max_speed_horizontal", "max_speed_up",
                     "max_speed_down"):
            value = getattr(self, name)
            if math.isfinite(value):
                out[name] = value
        if self.fence:
            out["fence"] = [list(v) for v in self.fence]
        if self.obstacles:
            out["obstacles"] = [ob.to_dict() for ob in self.obstacles]
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> World:
        """The world of `to_dict`'s dict. Raises ConfigurationError (or TypeError, ValueError,
        KeyError) on anything else."""
        keys = {"floor", "ceiling", "fence", "max_speed_horizontal", "max_speed_up",
                "max_speed_down", "obstacles"}
        if not isinstance(data, Mapping) or set(data) - keys:
            raise ConfigurationError(f"a world of keys {sorted(keys)}, got {data!r}")
        values: dict[str, Any] = {k: float(data[k]) for k in keys - {"fence", "obstacles"}
                                  if k in data}
        if "fence" in data:
            values["fence"] = tuple((float(x), float(y)) for x, y in data["fence"])
        obstacles: list[StaticObstacle] = []
        for ob in data.get("obstacles", []):
            if ob["kind"] == "box":
                obstacles.append(BoxObstacle(
                    tuple(float(v) for v in ob["min"]),  # type: ignore[arg-type]
                    tuple(float(v) for v in ob["max"]),  # type: ignore[arg-type]
                    float(ob["margin"])))
            elif ob["kind"] == "cylinder":
                obstacles.append(CylinderObstacle(
                    tuple(float(v) for v in ob["centre"]),  # type: ignore[arg-type]
                    float(ob["radius"]), float(ob.get("bottom", -math.inf)),
                    float(ob.get("top", math.inf)), float(ob["margin"])))
            else:
                raise ConfigurationError(f"unknown obstacle kind {ob['kind']!r}")
        values["obstacles"] = tuple(obstacles)
        return cls(**values)
