"""The failsafe braking of `planner.config.BrakingEnvelope`, simulated finely and without the
planner's own geometry (planner/safety/braking.py): what the braking tests and the fleet property
test fly. A rule-based jerk-limited stop integrated in small steps stands for the autopilot.
"""

from __future__ import annotations

import numpy as np

from planner.config import BrakingEnvelope

H = 5e-4
"""[s] Integration step of the fine simulation (its stops are within 1.5 mm of exact ones)."""


def stop_1d(v: np.ndarray | float, a: np.ndarray | float, decel: np.ndarray | float,
            jerk: float, t_max: float, h: float = H) -> np.ndarray:
    """Displacements (K, ...) every h [s] (K = t_max / h + 1) of 1-D stops from speeds v [m/s]
    and accelerations a [m/s^2] (arrays that broadcast): ramp the acceleration at -jerk down
    to -decel (or up to it from below), until ramping it back to zero at +jerk ends the
    motion; then hold."""
    v, a, A = np.broadcast_arrays(*(np.asarray(x, float) for x in (v, a, decel)))
    s = np.where(v + a * np.abs(a) / (2 * jerk) >= 0, 1.0, -1.0)  # the net braking's way
    v, a = s * v, s * a
    x = np.zeros_like(v)
    final = np.zeros(v.shape, bool)
    done = np.zeros(v.shape, bool)
    out = np.empty((int(round(t_max / h)) + 1, *v.shape))
    out[0] = 0.0
    for i in range(1, out.shape[0]):
        final |= (a < 0) & (v <= a * a / (2 * jerk))
        j = np.where(final, jerk, np.where(a > -A, -jerk, np.where(a < -A - 1e-9, jerk, 0.0)))
        j = np.where(done, 0.0, j)
        step = np.where(done, 0.0, h)
        x = x + v * step + a * step * step / 2 + j * step**3 / 6
        v = v + a * step + j * step * step / 2
        a = a + j * step
        clamp = ~final & (((j < 0) & (a < -A)) | ((j > 0) & (a > -A)))
        a = np.where(clamp, -A, a)
        done |= final & ((a >= 0) | (v <= 0))
        out[i] = x
    return s * out


def brake(envelope: BrakingEnvelope, p: np.ndarray, v: np.ndarray, a: np.ndarray,
          t_max: float, h: float = H, back_to_altitude: bool = False) -> np.ndarray:
    """Positions (K, ..., 3) every h [s] (K = t_max / h + 1) after the last setpoint, from
    positions p, velocities v and last commanded accelerations a (..., 3): a held for the
    delay, then horizontally a stop along the horizontal velocity and one across it,
    vertically one of its own; with `back_to_altitude` the vehicle then flies back to the
    altitude it had at the switch (as PX4's Hold)."""
    p, v, a = np.broadcast_arrays(*(np.asarray(x, float) for x in (p, v, a)))
    K = int(round(t_max / h)) + 1
    t = (np.arange(K) * h).reshape(K, *([1] * (p.ndim - 1)), 1)
    d = envelope.delay
    held = np.minimum(t, d)
    out = p + v * held + 0.5 * a * held**2
    pb, vb = p + v * d + 0.5 * a * d * d, v + a * d
    flat = np.array([1.0, 1.0, 0.0])
    vh, ah = vb * flat, a * flat
    nv = np.linalg.norm(vh, axis=-1, keepdims=True)
    na = np.linalg.norm(ah, axis=-1, keepdims=True)
    u = np.where(nv > 1e-12, vh / np.maximum(nv, 1e-12),
                 np.where(na > 1e-12, ah / np.maximum(na, 1e-12), np.array([1.0, 0.0, 0.0])))
    w = np.stack([-u[..., 1], u[..., 0], np.zeros_like(u[..., 0])], axis=-1)
    speeds = np.stack([(vh * u).sum(-1), np.zeros(u.shape[:-1]), vb[..., 2]], axis=-1)
    accels = np.stack([(a * u).sum(-1), (a * w).sum(-1), a[..., 2]], axis=-1)
    limits = np.array([envelope.horizontal_deceleration] * 2 + [envelope.vertical_deceleration])
    moves = stop_1d(speeds, accels, limits, envelope.jerk, t_max, h)  # (K, ..., 3): u, w, z
    lag = np.maximum(np.rint((t[..., 0] - d) / h).astype(int), 0)  # samples since brake start
    idx = np.clip(lag, 0, K - 1)
    moved = np.take_along_axis(moves, np.broadcast_to(idx[..., None], moves.shape), axis=0)
    up = moved[..., 2]
    if back_to_altitude:
        # After the vertical stop, glide back to the switch altitude within 1 s.
        settled = np.abs(np.diff(moves[..., 2], axis=0)) > 1e-12
        last = np.where(settled.any(axis=0), K - 1 - np.argmax(settled[::-1], axis=0), 0)
        stop_z = np.take_along_axis(moves[..., 2], last[None], axis=0)[0]
        since = np.clip((lag - last[None]) * h, 0.0, 1.0)
        smooth = 0.5 - 0.5 * np.cos(np.pi * since)
        target = p[..., 2] - pb[..., 2]
        up = np.where(lag > last[None], stop_z + (target - stop_z) * smooth, up)
    braked = pb + moved[..., :1] * u + moved[..., 1:2] * w \
        + up[..., None] * np.array([0.0, 0.0, 1.0])
    return np.where(t > d, braked, out)
