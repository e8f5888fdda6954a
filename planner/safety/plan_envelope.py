"""Where a vehicle flying a plan can be once its own failsafe takes over at any instant of it:
the `PlanEnvelope` of a plan, from the one-switch bounds of planner/safety/braking.py.

Every state of a plan (`PlanEnvelope`). A plan of zero-order-hold steps holds a_k over step k
[kT, (k+1)T). A switch at kT + s keeps a_k, so during its delay the vehicle is at

    e_k(t) = p_k + v_k (t - kT) + a_k (t - kT)^2 / 2,

whatever s is: the delay positions of step k's switches are that one curve over
[kT, (k+1)T + d]. Over step n the vehicle is on its plan or on one of the curves of the steps
whose delay reaches step n: `delay_tubes` holds them all in one capsule per step, along the
plan's chord, time-indexed (it holds during step n only). After the delay, the boxes of all
switches in step k lie in one box in the frame of the switch at the step's middle (m), whose
capsule is `PlanEnvelope.start/end/radius[k]`: its brake-start point moves by at most
|v_mh| T/2 + |a_k| T^2/8 along u and |a_k| T^2/8 across it; u turns by at most
eps = |a_w| (T/2) / (|v_mh| - |a_kh| T/2) (only the horizontal acceleration across u turns it),
which moves an along-u reach xi by at most |xi| min(eps, 1) across; the reaches are taken at
the extremes of the speeds and of a's parts over the step (U is monotone); and the altitudes
at the switch and at brake start are ranges of quadratics. It is occupied from step
`active_from[k]` on: the first step that reaches kT + d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope
from planner.safety.braking import (
    box_capsule,
    horizontal_frame,
    stop_final,
    stop_reach,
    stop_time,
    vertical_reach,
)
from planner.safety.continuous import norms

Array = npt.NDArray[np.float64]

_EPS = 1e-12
_X = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class PlanEnvelope:
    """Where a vehicle flying a plan of L zero-order-hold steps of T [s] can be once its
    failsafe takes over at any instant (module docstring), spread included.

    Attributes:
        tube_start, tube_end: (L, 3) [m] over step n the vehicle, on its plan or in a delay,
            is in the capsule from tube_start[n] to tube_end[n] of radius tube_radius[n].
        tube_radius: (L,) [m].
        start, end: (L, 3) [m] the capsule of the braking of the switches in each step.
        radius: (L,) [m] its radius.
        active_from: (L,) the first step each braking capsule may be occupied.
        settled_from: (L,) the last step of each braking: from the next on the vehicle is in
            its stop capsule.
        stop_start, stop_end, stop_radius: (L, 3), (L, 3), (L,) [m] the capsule of the
            places the switches of each step stop at (from active_from on, for ever).
    """

    tube_start: Array
    tube_end: Array
    tube_radius: Array
    start: Array
    end: Array
    radius: Array
    active_from: npt.NDArray[np.int64]
    settled_from: npt.NDArray[np.int64]
    stop_start: Array
    stop_end: Array
    stop_radius: Array


def delay_tubes(positions: Array, velocities: Array, accelerations: Array, dt: float,
                lags: int, spread: float) -> tuple[Array, Array, Array]:
    """Per step n of a plan (positions, velocities (L + 1, 3), accelerations (L, 3)), the
    capsule (start, end (L, 3) [m], radius (L,) [m]) holding the plan and the delay
    extrapolations e_k of the `lags` steps before it over that step, plus `spread`.

    Its axis u is the plan's chord over the step. Each arc y(s) = y0 + w s + a s^2 / 2
    (s in [0, T]) projects onto u as a scalar quadratic, whose range is exact (its ends and
    its vertex); across u it stays within the larger end's distance plus |a_perp| T^2 / 8 of
    the axis (a_perp: a across u). So a straight motion's tube is its chord exactly, and a
    pair at its floor stays there when it moves apart."""
    p, v, a = positions[..., :-1, :], velocities[..., :-1, :], accelerations
    L, T = a.shape[-2], float(dt)
    n = np.arange(L)[:, None]
    m = np.arange(lags + 1)[None, :]
    valid = n - m >= 0
    k = np.where(valid, n - m, n)  # no step before the plan: the plan itself
    tm = (np.where(valid, m, 0) * T)[..., None]
    pk, vk, ak = p[..., k, :], v[..., k, :], a[..., k, :]  # (..., L, M, 3)
    origin = p
    y0 = pk + vk * tm + 0.5 * ak * tm * tm - origin[..., None, :]  # each arc at its start
    w = vk + ak * tm
    chord = positions[..., 1:, :] - positions[..., :-1, :]
    length = norms(chord)
    u = np.where((length > 1e-12)[..., None],
                 chord / np.maximum(length, 1e-12)[..., None], _X)[..., None, :]
    q0 = (y0 * u).sum(axis=-1)
    q1v = (w * u).sum(axis=-1)
    q2 = (ak * u).sum(axis=-1)
    q1 = q0 + q1v * T + 0.5 * q2 * T * T
    vertex = np.where(np.abs(q2) > _EPS, -q1v / np.where(np.abs(q2) > _EPS, q2, 1.0), -1.0)
    inside = (vertex > 0.0) & (vertex < T)
    qv = np.where(inside, q0 + q1v * vertex + 0.5 * q2 * vertex * vertex, q0)
    lo = np.minimum(np.minimum(q0, q1), qv).min(axis=-1)
    hi = np.maximum(np.maximum(q0, q1), qv).max(axis=-1)
    y1 = y0 + w * T + 0.5 * ak * T * T
    across0 = norms(y0 - q0[..., None] * u)
    across1 = norms(y1 - q1[..., None] * u)
    bend = norms(ak - q2[..., None] * u) * T * T / 8.0
    radius = (np.maximum(across0, across1) + bend).max(axis=-1)
    u = u[..., 0, :]
    return origin + lo[..., None] * u, origin + hi[..., None] * u, radius + spread


def _quadratic_range(c0: Array, c1: Array, c2: Array, lo: float,
                     hi: float) -> tuple[Array, Array]:
    """The range of c0 + c1 s + c2 s^2 / 2 over s in [lo, hi] (its ends and its vertex)."""
    def at(s: Array | float) -> Array:
        return np.asarray(c0 + c1 * s + 0.5 * c2 * s * s)
    vertex = np.where(np.abs(c2) > _EPS, -c1 / np.where(np.abs(c2) > _EPS, c2, 1.0), lo)
    inside = (vertex > lo) & (vertex < hi)
    mid = np.where(inside, at(np.clip(vertex, lo, hi)), at(lo))
    return (np.minimum(np.minimum(at(lo), at(hi)), mid),
            np.maximum(np.maximum(at(lo), at(hi)), mid))


def plan_envelope(positions: Array, velocities: Array, accelerations: Array, dt: float,
                  envelope: BrakingEnvelope) -> PlanEnvelope:
    """The `PlanEnvelope` of a plan: positions, velocities (L + 1, 3), accelerations (L, 3)
    (or of plans stacked along leading axes: (..., L + 1, 3) and so on)."""
    p, v, a = positions[..., :-1, :], velocities[..., :-1, :], accelerations
    L, T, d = a.shape[-2], float(dt), envelope.delay
    Ah, Av, J = envelope.horizontal_deceleration, envelope.vertical_deceleration, envelope.jerk
    lags = max(int(math.ceil(d / T - 1e-9)), 0)
    tube = delay_tubes(positions, velocities, accelerations, T, lags, envelope.spread)
    h = 0.5 * T
    pm = p + v * (h + d) + 0.5 * a * (h + d) ** 2  # brake start of the middle switch
    vm = v + a * (h + d)
    u, w, speed = horizontal_frame(vm, a)
    ah = norms(a * np.array([1.0, 1.0, 0.0]))
    au, aw = (a * u).sum(-1), np.abs((a * w).sum(-1))
    # Only the horizontal acceleration across u turns u: by at most atan(|a_w| h / slow).
    slow = speed - ah * h
    turn = np.where(slow > _EPS, np.minimum(aw * h / np.maximum(slow, _EPS), 2.0), 2.0)
    ahead = stop_reach(speed + ah * h, np.clip(au + ah * turn, 0.0, ah), Ah, J)
    behind = stop_reach(0.0, np.clip(-au + ah * turn, 0.0, ah), Ah, J)
    lateral = stop_reach(0.0, np.minimum(aw + ah * turn, ah), Ah, J)
    # The brake-start point along u over the step, and the lateral stop turned with w.
    slide = speed * h + ah * h * h / 2.0 + lateral * np.minimum(turn, 1.0)
    across = lateral + ah * h * h / 2.0 + np.maximum(ahead, behind) * np.minimum(turn, 1.0)
    vz, az = vm[..., 2], a[..., 2]
    down, up = vertical_reach(vz - np.abs(az) * h, vz + np.abs(az) * h, az, Av, J)
    # Altitudes relative to the middle switch's brake start: its brake start over the step,
    # and the altitude at the switch (which PX4's Hold flies back to).
    b_lo, b_hi = _quadratic_range(np.zeros_like(vz), vz, az, -h, h)
    s_lo, s_hi = _quadratic_range(p[..., 2] - pm[..., 2], v[..., 2], az, 0.0, T)
    z_lo = np.minimum(b_lo + down, s_lo)
    z_hi = np.maximum(b_hi + up, s_hi)
    start, end, radius = box_capsule(pm, u, w, (-(behind + slide), ahead + slide), across,
                                  (z_lo, z_hi), envelope.spread)
    active = np.broadcast_to(np.arange(L) + max(lags - 1, 0), radius.shape)
    # Where the stops end: the final displacements grow with the speed and the acceleration
    # (monotone, as the reach), so the step's extremes bound them; vertically PX4 may rest
    # at the switch altitude instead.
    speed_lo = np.maximum(speed - ah * h, 0.0)
    along_lo = np.clip(au - ah * turn, -ah, ah)
    along_hi = np.clip(au + ah * turn, -ah, ah)
    last_lo = stop_final(speed_lo, along_lo, Ah, J)
    last_hi = stop_final(speed + ah * h, along_hi, Ah, J)
    z_stop = (stop_final(vz - np.abs(az) * h, az, Av, J),
              stop_final(vz + np.abs(az) * h, az, Av, J))
    zs_lo = np.minimum(b_lo + z_stop[0], s_lo)
    zs_hi = np.maximum(b_hi + z_stop[1], s_hi)
    reach = np.maximum(np.abs(last_lo), np.abs(last_hi))
    stop = box_capsule(pm, u, w, (last_lo - slide, last_hi + slide),
                    lateral + ah * h * h / 2.0 + reach * np.minimum(turn, 1.0), (zs_lo, zs_hi),
                    envelope.spread)
    # The braking lasts at most `stop_time` after its start, (k + 1) T + d at the latest.
    longest = np.maximum(np.maximum(stop_time(speed + ah * h, ah, Ah, J),
                                    stop_time(0.0, ah, Ah, J)),
                         stop_time(np.abs(vz) + np.abs(az) * h, np.abs(az), Av, J))
    settled = np.ceil((np.arange(1, L + 1) * T + d + longest) / T - 1e-9).astype(np.int64)
    return PlanEnvelope(*tube, start, end, radius, active, np.maximum(settled, active), *stop)
