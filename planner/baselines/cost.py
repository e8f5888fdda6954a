"""The prediction QP's cost of an input sequence: what the centralised baseline minimises and
what the ADMM's plans are judged by.

`prediction_cost` is the prediction QP's objective of an input sequence u flown from the
round's state (p0, v0) towards the round's reference r,

    J(u) = sum_{k=1}^{N-1} (x(k) - r)' Q (x(k) - r) + sum_{k=0}^{N-1} R u(k)'u(k)
         + (x(N) - r)' Q_N (x(N) - r),    x = (p, v) per axis, r at rest,

on the planning model; the prediction QP's 1/2 u'Hu + g'u is J(u) - J(0), and the joined QP's
1/2 z'Pz + q'z + constant is the sum of J over the drones.
"""

from __future__ import annotations

import functools

import numpy as np
import numpy.typing as npt

from planner.admm.model import model_for, round_config, stage_weights, terminal_weight
from planner.config import PlannerConfig

Array = npt.NDArray[np.float64]


def prediction_cost(config: PlannerConfig, p0: Array, v0: Array, r: Array, u: Array) -> float:
    """J(u) of inputs u (N, 3) [m/s^2] from p0 [m], v0 [m/s] towards r [m] (module docstring)
    with the round's weights (planner/admm/model.py `round_config`: stiffer near r); a
    shorter u is padded with zeros, a longer one cut to the horizon N."""
    config = round_config(config, p0, v0, r)
    n = config.horizon
    u = np.asarray(u, float)[:n]
    if u.shape[0] < n:
        u = np.vstack([u, np.zeros((n - u.shape[0], 3))])
    Q, R, Q_N, (Px, Pu, Vx, Vu) = objective(config)
    x0 = np.vstack([p0, v0])
    p = Px @ x0 + Pu @ u - np.asarray(r, float)[None]  # p(1..N) - r
    v = Vx @ x0 + Vu @ u
    stage = Q[0, 0] * np.sum(p[:-1] ** 2) + Q[1, 1] * np.sum(v[:-1] ** 2)
    end = np.stack([p[-1], v[-1]])  # (2, 3): per axis (position error, velocity)
    terminal = float(np.einsum("ia,ij,ja->", end, Q_N, end))
    return float(stage + R * np.sum(u**2) + terminal)


@functools.lru_cache(maxsize=16)
def objective(config: PlannerConfig) -> tuple[Array, float, Array, tuple[Array, ...]]:
    """Q, R, Q_N and the rollout matrices (Px, Pu, Vx, Vu) of `config`, computed once."""
    model = model_for(config)
    Q, R = stage_weights(config)
    return Q, R, terminal_weight(model, Q, R), model.rollout_matrices(config.horizon)
