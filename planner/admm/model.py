"""The double-integrator model (seed eq. 4 and 6) and its terminal weight Q_N (seed eq. 3).

The three axes are identical and decoupled, so everything here is per axis: the state is
(position [m], velocity [m/s]) and the input is the acceleration [m/s^2].
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt
import scipy.linalg

from planner.config import PlannerConfig
from planner.exceptions import ConfigurationError

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class DoubleIntegrator:
    """x(k+1) = A x(k) + B u(k) for one axis.

    Attributes:
        dt: Step T in [s].
        exact: True for the zero-order-hold discretisation B = [T^2/2, T] (exact for an
            acceleration held constant over the step); False for the seed's Euler B = [0, T].
    """

    dt: float
    exact: bool = True

    @cached_property
    def A(self) -> Array:
        return np.array([[1.0, self.dt], [0.0, 1.0]])

    @cached_property
    def B(self) -> Array:
        first = 0.5 * self.dt * self.dt if self.exact else 0.0
        return np.array([[first], [self.dt]])

    def rollout_matrices(self, horizon: int) -> tuple[Array, Array, Array, Array]:
        """Matrices of the condensed dynamics over `horizon` steps.

        Returns:
            (Px, Pu, Vx, Vu) such that for k = 1..N, stacked by row k-1,
            p = Px @ [p0, v0] + Pu @ u and v = Vx @ [p0, v0] + Vu @ u.
            Shapes (N, 2), (N, N), (N, 2), (N, N), read-only (shared between callers).
        """
        return _rollout_matrices(self.dt, float(self.B[0, 0]), horizon)

    def simulate(self, p0: Array, v0: Array, u: Array) -> tuple[Array, Array]:
        """Positions and velocities, shape (N + 1, 3), from (3,) p0, v0 and (N, 3) inputs u."""
        n = u.shape[0]
        Px, Pu, Vx, Vu = self.rollout_matrices(n)
        x0 = np.vstack([p0, v0])  # (2, 3)
        p = np.vstack([p0, Px @ x0 + Pu @ u])
        v = np.vstack([v0, Vx @ x0 + Vu @ u])
        return p, v


@functools.lru_cache(maxsize=64)
def _rollout_matrices(T: float, b_p: float, n: int) -> tuple[Array, Array, Array, Array]:
    """DoubleIntegrator.rollout_matrices for step T [s], position gain b_p of B, n steps."""
    k = np.arange(1, n + 1, dtype=float)
    Px = np.column_stack([np.ones(n), k * T])
    Vx = np.column_stack([np.zeros(n), np.ones(n)])
    # Effect of u(m) on p(k), v(k) for m < k.
    kk = np.arange(1, n + 1)[:, None]
    mm = np.arange(n)[None, :]
    steps = (kk - mm).astype(float)  # k - m
    after = kk > mm
    Pu = np.where(after, T * T * (steps - 1.0) + b_p, 0.0)
    Vu = np.where(after, T, 0.0)
    for matrix in (Px, Pu, Vx, Vu):
        matrix.setflags(write=False)
    return Px, Pu, Vx, Vu


def brake_inputs(v0: Array, steps: int, dt: float, max_acc: float) -> Array:
    """Accelerations (steps, 3) [m/s^2] that stop velocity v0 [m/s] as fast as the per-axis
    bound `max_acc` [m/s^2] allows, then hold."""
    # Per axis: full braking for as many whole steps as the speed allows, the remainder in
    # the next step, then nothing (what u(k) = clip(-v(k) / T, -a, a) step by step gives).
    v = np.asarray(v0, float)
    speed = np.abs(v)
    whole = np.floor(speed / (max_acc * dt))
    k = np.arange(steps, dtype=float)[:, None]
    rest = (speed - whole * max_acc * dt) / dt
    u = np.where(k < whole, max_acc, np.where(k == whole, rest, 0.0))
    return np.asarray(-np.sign(v) * u)


def model_for(config: PlannerConfig) -> DoubleIntegrator:
    return DoubleIntegrator(dt=config.dt, exact=config.model == "zoh")


def stage_weights(config: PlannerConfig) -> tuple[Array, float]:
    """Per-axis Q (2x2, position and velocity) and R (scalar) of the seed's objective (2)."""
    return np.diag([config.q_position, config.q_velocity]), config.r_acceleration


def terminal_weight(model: DoubleIntegrator, Q: Array, R: float) -> Array:
    """Q_N, the solution of the discrete algebraic Riccati equation (seed eq. 3), per axis."""
    try:
        Q_N = scipy.linalg.solve_discrete_are(model.A, model.B, Q, np.array([[R]]))
    except (np.linalg.LinAlgError, ValueError) as e:
        raise ConfigurationError(
            f"the Riccati equation has no stabilising solution for Q={Q.tolist()}, R={R}: "
            "use q_position > 0 and r_acceleration > 0"
        ) from e
    return np.asarray(0.5 * (Q_N + Q_N.T))


def round_config(config: PlannerConfig, p0: Array, v0: Array, r: Array) -> PlannerConfig:
    """The settings whose weights a drone at `p0` [m], `v0` [m/s] plans a round towards `r`
    [m] with: `settling_config` once it would be within `settle_radius` of r by the next
    replan at its speed (a drone arriving fast would otherwise pass r within the round before
    it settles), `config` itself otherwise (and without a radius)."""
    near = float(np.linalg.norm(np.asarray(p0, float) - np.asarray(r, float)))
    reach = float(np.linalg.norm(v0)) * config.replan_period
    settling = config.settle_radius > 0 and near - reach < config.settle_radius
    return settling_config(config) if settling else config


@functools.lru_cache(maxsize=32)
def settling_config(config: PlannerConfig) -> PlannerConfig:
    """`config` with q_position times settle_stiffness and the velocity weight that damps
    the double integrator critically under it: with Q = diag(q, q_v) and R = r per axis the
    closed loop is s^2 + sqrt(2 w^2 + q_v / r) s + w^2, w^2 = sqrt(q / r), critical at
    q_v = 2 sqrt(q r)."""
    q = config.q_position * config.settle_stiffness
    q_v = max(config.q_velocity, 2.0 * float(np.sqrt(q * config.r_acceleration)))
    # with no radius of its own: the settling weights are not stiffened again
    return dataclasses.replace(config, q_position=q, q_velocity=q_v, settle_radius=0.0)
