"""Where a vehicle can be once its own failsafe takes over: the braking model of
`planner.config.BrakingEnvelope` and sound bounds of it for one state (for every state of a plan:
planner/safety/plan_envelope.py).

The model (BrakingEnvelope's docstring): from the last setpoint, with the vehicle at (p, v) and
last commanded acceleration a, it keeps a for the `delay` d, then brakes: horizontally along its
horizontal velocity at that moment, vertically on its own, each a jerk-limited time-optimal
stop; then it holds (PX4's Hold may come back to the altitude it had at the switch: the bound
covers that too); anywhere within `spread` of that.

One axis (`stop_*`). The stop from speed v and acceleration a with deceleration limit A and
jerk limit J ramps the acceleration at -J to -a_p, holds it, and ramps it back to 0 at +J,
reaching v = 0 and a = 0 together:

    a_p = min(A, sqrt(J v + a^2 / 2)),   t1 = (a + a_p) / J,
    t2 = max(0, (v + a^2 / (2 J) - A^2 / J) / A),   t3 = a_p / J,

for v + a|a| / (2 J) >= 0 (else the same for (-v, -a), mirrored: the speed overshoots and comes
back). `stop_reach(v, a)` for v, a >= 0 is its final displacement U(v, a): the motion is then
monotone, and U grows with v and a and shrinks with A (tests/test_braking.py checks all three,
and that U(v, max(a, 0)) bounds the forward reach and U(0, max(-a, 0)) the backward one for any
a, against a fine simulation of the stop that shares none of this code).

One state (`switch_bound`). At brake start (p_b, v_b, a) take the frame u along the horizontal
velocity, w across it (horizontal) and z up. The model moves along u by a stop from
(|v_bh|, a.u), along w by a stop from (0, |a.w|) (the horizontal acceleration across u taken to
zero), along z by a stop from (v_bz, a_z); so after the delay the vehicle stays in the box

    u in [-U(0, a_u-), U(|v_bh|, a_u+)],   w in +-U(0, |a_w|),
    z in [-U(|v_bz-|, a_z-), U(v_bz+, a_z+)], widened to the altitude at the switch,

about p_b (a_u+ and a_u- the parts of a.u ahead and behind, and so on), plus the spread. The
certificate holds it in a capsule along its longest side (radius: the other two half-sides'
diagonal, plus the spread) and takes it as occupied from brake start on, forever: a stopped
vehicle stays.

Every state of a plan: planner/safety/plan_envelope.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope
from planner.safety.continuous import norms

Array = npt.NDArray[np.float64]

_EPS = 1e-12
_X = np.array([1.0, 0.0, 0.0])
_Z = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class StopPhases:
    """The time-optimal stop of one axis, per element, in mirrored coordinates (sign * v,
    sign * a): the acceleration goes from sign * a to -peak at jerk `jerk1` over t1 [s], holds
    -peak over t2, and returns to 0 at +jerk over t3."""

    sign: Array
    peak: Array
    t1: Array
    jerk1: Array
    t2: Array
    t3: Array


def stop_phases(v: npt.ArrayLike, a: npt.ArrayLike, decel: npt.ArrayLike,
                jerk: float) -> StopPhases:
    """The phases of the time-optimal stop from speed v [m/s] and acceleration a [m/s^2]
    (arrays that broadcast) with deceleration limit `decel` [m/s^2] and jerk limit `jerk`
    [m/s^3]."""
    v, a, A = np.broadcast_arrays(np.asarray(v, float), np.asarray(a, float),
                                  np.asarray(decel, float))
    J = float(jerk)
    residual = v + a * np.abs(a) / (2.0 * J)  # the speed left once a is ramped to zero
    sign = np.where(residual >= 0.0, 1.0, -1.0)
    vm, am = sign * v, sign * a
    peak = np.minimum(A, np.sqrt(np.maximum(J * vm + 0.5 * am * am, 0.0)))
    jerk1 = np.where(am >= -peak, -J, J)
    t1 = np.abs(am + peak) / J
    v1 = vm + am * t1 + 0.5 * jerk1 * t1 * t1
    t2 = np.where(peak > _EPS, np.maximum(v1 - 0.5 * peak * peak / J, 0.0)
                  / np.maximum(peak, _EPS), 0.0)
    return StopPhases(sign, peak, t1, jerk1, t2, peak / J)


def stop_state(v: npt.ArrayLike, a: npt.ArrayLike, decel: npt.ArrayLike, jerk: float,
               tau: npt.ArrayLike) -> tuple[Array, Array, Array]:
    """Displacement [m], speed [m/s] and acceleration [m/s^2] at `tau` [s] (>= 0) into the
    stop from (v, a) (`stop_phases`); all arguments broadcast."""
    ph = stop_phases(v, a, decel, jerk)
    s, p, J = ph.sign, ph.peak, float(jerk)
    vm = s * np.asarray(v, float)
    am = s * np.asarray(a, float)
    tau = np.asarray(tau, float)
    t1 = np.minimum(tau, ph.t1)
    x = vm * t1 + 0.5 * am * t1**2 + ph.jerk1 * t1**3 / 6.0
    vel = vm + am * t1 + 0.5 * ph.jerk1 * t1**2
    acc = am + ph.jerk1 * t1
    t2 = np.clip(tau - ph.t1, 0.0, ph.t2)
    x = x + vel * t2 - 0.5 * p * t2**2
    vel = vel - p * t2
    acc = np.where(tau > ph.t1, -p, acc)
    t3 = np.clip(tau - ph.t1 - ph.t2, 0.0, ph.t3)
    x = x + vel * t3 - 0.5 * p * t3**2 + J * t3**3 / 6.0
    vel = vel - p * t3 + 0.5 * J * t3**2
    acc = np.where(tau > ph.t1 + ph.t2, -p + J * t3, acc)
    done = tau >= ph.t1 + ph.t2 + ph.t3
    vel = np.where(done, 0.0, vel)
    acc = np.where(done, 0.0, acc)
    return s * x, s * vel, s * acc


def stop_reach(v: npt.ArrayLike, a: npt.ArrayLike, decel: npt.ArrayLike,
               jerk: float) -> Array:
    """U(v, a): the final displacement [m] of the stop from speed v >= 0 [m/s] and
    acceleration a >= 0 [m/s^2] (the motion is monotone, so it is also the farthest point):
    `stop_state` at the stop's end, in closed form."""
    v, a, A = (np.asarray(x, float) for x in (v, a, decel))
    J = float(jerk)
    peak = np.minimum(A, np.sqrt(J * v + 0.5 * a * a))
    t1 = (a + peak) / J
    v1 = v + a * t1 - 0.5 * J * t1 * t1
    x = t1 * (v + t1 * (0.5 * a - J * t1 / 6.0))
    safe = np.maximum(peak, _EPS)
    t2 = np.where(peak > _EPS, np.maximum(v1 - 0.5 * peak * peak / J, 0.0) / safe, 0.0)
    x = x + t2 * (v1 - 0.5 * peak * t2)
    v2 = v1 - peak * t2
    t3 = peak / J
    return np.asarray(x + t3 * (v2 - t3 * (0.5 * peak - J * t3 / 6.0)))


def decel_along(u: Array, envelope: BrakingEnvelope) -> Array:
    """The braking deceleration [m/s^2] along unit vectors u (..., 3) within both limits:
    min(A_h / |u_h|, A_v / |u_z|) (for the planning side's speed limit)."""
    h = np.hypot(u[..., 0], u[..., 1])
    z = np.abs(u[..., 2])
    with np.errstate(divide="ignore"):
        return np.asarray(np.minimum(envelope.horizontal_deceleration / h,
                                     envelope.vertical_deceleration / z))


def horizontal_frame(v: Array, a: Array) -> tuple[Array, Array, Array]:
    """The horizontal unit vectors u along v's horizontal part (..., 3) (else along a's, else
    north), w = z x u across it, and v's horizontal speed."""
    vh = v * np.array([1.0, 1.0, 0.0])
    ah = a * np.array([1.0, 1.0, 0.0])
    speed = norms(vh)
    na = norms(ah)
    fallback = np.where((na > _EPS)[..., None], ah / np.maximum(na, _EPS)[..., None], _X)
    u = np.where((speed > _EPS)[..., None], vh / np.maximum(speed, _EPS)[..., None], fallback)
    w = np.stack([-u[..., 1], u[..., 0], np.zeros_like(u[..., 0])], axis=-1)
    return u, w, speed


def nominal(envelope: BrakingEnvelope, p: Array, v: Array, a: Array,
            tau: npt.ArrayLike) -> Array:
    """The model's position (T, 3) [m] at times `tau` (T,) [s] after a switch from position p,
    velocity v and last commanded acceleration a (each (3,)), without the spread (its
    vertical stop stays where it stops: PX4's return to the switch altitude is not in it)."""
    tau = np.asarray(tau, float)
    d, J = envelope.delay, envelope.jerk
    Ah, Av = envelope.horizontal_deceleration, envelope.vertical_deceleration
    held = np.minimum(tau, d)[:, None]
    out = p[None] + v[None] * held + 0.5 * a[None] * held**2
    pb, vb = p + v * d + 0.5 * a * d * d, v + a * d
    u, w, speed = horizontal_frame(vb, a)
    late = np.maximum(tau - d, 0.0)
    xi = stop_state(speed, float(a @ u), Ah, J, late)[0]
    eta = stop_state(0.0, float(a @ w), Ah, J, late)[0]
    zeta = stop_state(float(vb[2]), float(a[2]), Av, J, late)[0]
    braked = pb[None] + xi[:, None] * u[None] + eta[:, None] * w[None] + zeta[:, None] * _Z
    return np.where((tau > d)[:, None], braked, out)


def vertical_reach(vz_lo: Array, vz_hi: Array, az: Array, A: float,
                    J: float) -> tuple[Array, Array]:
    """(down, up) [m]: the lowest and highest the vertical stop from any speed in
    [vz_lo, vz_hi] [m/s] with acceleration az reaches (U is monotone in the speed)."""
    up = stop_reach(np.maximum(vz_hi, 0.0), np.maximum(az, 0.0), A, J)
    down = stop_reach(np.maximum(-vz_lo, 0.0), np.maximum(-az, 0.0), A, J)
    return -down, up


def box_capsule(origin: Array, u: Array, w: Array, along: tuple[Array, Array], across: Array,
             vertical: tuple[Array, Array], spread: float) -> tuple[Array, Array, Array]:
    """The capsule (start, end, radius) holding the box origin + [along] u + [-across, across]
    w + [vertical] z, plus `spread`: along its longest side, of radius the other two
    half-sides' diagonal (a box lies within that of its long axis)."""
    a_lo, a_hi = along
    z_lo, z_hi = vertical
    a_mid, z_mid = 0.5 * (a_lo + a_hi), 0.5 * (z_lo + z_hi)
    a_half, z_half = 0.5 * (a_hi - a_lo), 0.5 * (z_hi - z_lo)
    flat = (a_half >= z_half)[..., None]
    start = np.where(flat, origin + a_lo[..., None] * u + z_mid[..., None] * _Z,
                     origin + a_mid[..., None] * u + z_lo[..., None] * _Z)
    end = np.where(flat, origin + a_hi[..., None] * u + z_mid[..., None] * _Z,
                   origin + a_mid[..., None] * u + z_hi[..., None] * _Z)
    side = np.where(flat[..., 0], z_half, a_half)
    return start, end, np.sqrt(across * across + side * side) + spread


def switch_bound(envelope: BrakingEnvelope, p: Array, v: Array,
                 a: Array) -> tuple[Array, Array, float]:
    """The capsule (start [m], end [m], radius [m]) that holds the vehicle from its brake start
    on, after a switch from (p, v, a), spread included (the module's docstring)."""
    d, J = envelope.delay, envelope.jerk
    Ah, Av = envelope.horizontal_deceleration, envelope.vertical_deceleration
    pb, vb = p + v * d + 0.5 * a * d * d, v + a * d
    u, w, speed = horizontal_frame(vb, a)
    au, aw = float(a @ u), abs(float(a @ w))
    ahead = stop_reach(speed, max(au, 0.0), Ah, J)
    behind = stop_reach(0.0, max(-au, 0.0), Ah, J)
    across = stop_reach(0.0, aw, Ah, J)
    down, up = vertical_reach(np.asarray(vb[2]), np.asarray(vb[2]), np.asarray(a[2]), Av, J)
    back = p[2] - pb[2]  # the altitude at the switch, which PX4's Hold flies back to
    start, end, radius = box_capsule(pb, u, w, (-behind, ahead), across,
                                  (np.minimum(down, back), np.maximum(up, back)),
                                  envelope.spread)
    return start, end, float(radius)


def outside(envelope: BrakingEnvelope, p: npt.ArrayLike, v: npt.ArrayLike, a: npt.ArrayLike,
            tau: npt.ArrayLike, positions: npt.ArrayLike) -> Array:
    """How far [m] measured positions (T, 3) at times `tau` (T,) [s] after the last setpoint
    lie outside what the certificate assumes of a switch from (p, v, a): during the delay the
    ball of `spread` about the held-acceleration motion, after it the `switch_bound` capsule.
    <= 0 inside; for checking a measured braking against its envelope."""
    p, v, a = (np.asarray(x, float) for x in (p, v, a))
    tau = np.asarray(tau, float)
    x = np.asarray(positions, float)
    d = envelope.delay
    held = np.minimum(tau, d)[:, None]
    early = norms(x - (p + v * held + 0.5 * a * held**2)) - envelope.spread
    start, end, radius = switch_bound(envelope, p, v, a)
    late = point_segment_distance(x, start, end) - radius
    return np.where(tau <= d, early, np.minimum(early, late))


def point_segment_distance(x: Array, a: Array, b: Array) -> Array:
    """Distance (...) [m] of points x (..., 3) from the segments a -> b (..., 3)."""
    e = b - a
    ee = e[..., 0] ** 2 + e[..., 1] ** 2 + e[..., 2] ** 2
    t = ((x - a) * e).sum(axis=-1) / np.maximum(ee, 1e-18)
    return norms(x - (a + np.clip(t, 0.0, 1.0)[..., None] * e))


def stop_final(v: npt.ArrayLike, a: npt.ArrayLike, decel: npt.ArrayLike,
               jerk: float) -> Array:
    """[m] Where the stop from speed v [m/s] and acceleration a [m/s^2] (any signs) ends:
    `stop_state` at the stop's end, in closed form."""
    ph = stop_phases(v, a, decel, jerk)
    s, p, J = ph.sign, ph.peak, float(jerk)
    vm = s * np.asarray(v, float)
    am = s * np.asarray(a, float)
    t1 = ph.t1
    x = t1 * (vm + t1 * (0.5 * am + ph.jerk1 * t1 / 6.0))
    v1 = vm + t1 * (am + 0.5 * ph.jerk1 * t1)
    x = x + ph.t2 * (v1 - 0.5 * p * ph.t2)
    v2 = v1 - p * ph.t2
    t3 = ph.t3
    return np.asarray(s * (x + t3 * (v2 - t3 * (0.5 * p - J * t3 / 6.0))))


def stop_time(v: npt.ArrayLike, a: npt.ArrayLike, decel: float, jerk: float) -> Array:
    """[s] An upper bound of how long the stop from any speed up to |v| [m/s] and any
    acceleration up to |a| [m/s^2] lasts: (|a| + 2 A) / J + (|v| + a^2 / (2 J)) / A (its ramps
    and its hold at most; it grows with |v| and |a|)."""
    v, a = np.abs(np.asarray(v, float)), np.abs(np.asarray(a, float))
    return np.asarray((a + 2.0 * decel) / jerk + (v + a * a / (2.0 * jerk)) / decel)
