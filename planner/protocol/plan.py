"""Data that crosses the planner's boundary: a replan request and the plans it returns.

Frame: the fleet frame, x north, y east, z up, positions in [m], velocities in [m/s],
accelerations in [m/s^2], times in [s].
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope

Array = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Obstacle:
    """A non-cooperating body (e.g. a lost vehicle) the fleet plans around.

    Attributes:
        positions: Predicted positions over the horizon, shape (N + 1, 3) [m], row k at t0 + k*dt.
    """

    positions: Array

    @classmethod
    def constant_velocity(
        cls, position: Array, velocity: Array, horizon: int, dt: float, coast: float = 0.0
    ) -> Obstacle:
        """An obstacle that moves with `velocity` [m/s] for `coast` [s], then stays put."""
        t = np.minimum(np.arange(horizon + 1) * dt, coast)
        return cls(np.asarray(position, float)[None, :] + t[:, None] * np.asarray(velocity, float))


@dataclass(frozen=True)
class ReplanRequest:
    """What the ground station hands the planner at each replan.

    Attributes:
        round_id: Increasing replan counter.
        t0: Time of the states in [s].
        positions: Current positions, shape (M, 3) [m].
        velocities: Current velocities, shape (M, 3) [m/s].
        references: Goal positions, shape (M, 3) [m] (goal velocity is zero).
        adjacency: Communication graph, shape (M, M), symmetric, False on the diagonal.
        active: Which drones plan this round, shape (M,); inactive ones are ignored entirely.
        obstacles: Non-cooperating bodies every active drone must avoid.
        flown: The plan each drone is flying now, if the caller knows it (None per drone for
            none). It is the round's warm start and fallback; without it the planner assumes
            its own last plans are being flown (true on the ideal plant, not when a late
            replan was dropped).
        independent: True for the graph kind "none", the seed's demonstration: every drone
            plans alone and ignores the others (so they collide). Otherwise every pair is
            certified, talking or not.
        iteration_budget: Wall time [s] the agents may spend from the round's start before
            they stop iterating, as at the iteration cap (None: no limit, so the plans depend
            only on the request). The station sets it from its replan deadline: a plan that
            is late is not flown, one of fewer iterations still is, certified or fallen back.
        components: Each drone's connected component of the round's graph (among the active
            drones), as a label per drone: the smallest index of its component, shape (M,).
            Computed once by the station (`planner.graph.topology`) so that no agent needs the
            whole fleet's adjacency for it; None: each agent computes its own from `adjacency`.
        diameters: The hop diameter of each drone's component, shape (M,) (with `components`).
        braking: What each vehicle's own failsafe does when its setpoints stop (one per
            drone, None for a drone whose failsafe is not modelled; None: none is). The
            certificate then holds whichever vehicles switch to that braking, at any instant
            of the plans they fly (planner/safety/certificate.py). The station fills it from
            each vehicle's autopilot, `plan` and `sim` from the scenario's [failsafe].
        margins: Per drone, the separation [m] its pairs keep on top of the planner's
            min_separation, shape (M,) >= 0: drones i and j keep min_separation + margins[i]
            + margins[j], and i keeps min_separation + margins[i] from a lost vehicle. The
            station widens a vehicle that tracks its plans worse than its share of the
            tracking margin (gcs.tracking.margins); None: zeros.
    """

    round_id: int
    t0: float
    positions: Array
    velocities: Array
    references: Array
    adjacency: npt.NDArray[np.bool_]
    active: npt.NDArray[np.bool_] | None = None
    obstacles: tuple[Obstacle, ...] = ()
    flown: tuple[Plan | None, ...] | None = None
    independent: bool = False
    iteration_budget: float | None = None
    components: tuple[int, ...] | None = None
    diameters: tuple[int, ...] | None = None
    braking: tuple[BrakingEnvelope | None, ...] | None = None
    margins: Array | None = None

    @property
    def size(self) -> int:
        return int(self.positions.shape[0])

    def pair_margins(self, i: int, others: Sequence[int]) -> Array:
        """margins[i] + margins[j] [m] for each drone j of `others`, shape (J,)."""
        return pair_margins(self.margins, i, others)

    def is_active(self, i: int) -> bool:
        return True if self.active is None else bool(self.active[i])


def pair_margins(margins: Array | None, i: int, others: Sequence[int]) -> Array:
    """margins[i] + margins[j] [m] for each drone j of `others`, shape (J,), from per-drone
    `margins` (M,) (`ReplanRequest.margins`; None: zeros)."""
    if margins is None or not len(others):
        return np.zeros(len(others))
    m = np.asarray(margins, float)
    return np.asarray(m[i] + m[np.asarray(list(others), int)])


@dataclass(frozen=True)
class Plan:
    """One drone's plan over the horizon.

    Attributes:
        drone: Index of the drone in the fleet.
        round_id: The request's round id.
        t0: Time of positions[0] in [s].
        dt: Step T in [s].
        positions: Shape (N + 1, 3) [m]; positions[0] is the state the plan started from.
        velocities: Shape (N + 1, 3) [m/s].
        accelerations: Shape (N, 3) [m/s^2]; accelerations[k] is held over [t0+kT, t0+(k+1)T).
        candidate: Which candidate this is: "full" (the round's ADMM plan until the next
            replan, then braking to rest: the plan it commits to), "short" (the same, braking
            sooner, because the full one ran into another drone's committed plan) or "tail"
            (the committed plan's rest); all but "full" are fallbacks.
        certified: False when no candidate passed the certificate and this one was flown
            anyway (the one of largest margin): a reported event, never silent.
        iterations: ADMM iterations used.
        primal_residual: Largest gap between predicted and coordinated positions in [m].
        dual_residual: Largest change of the coordinated positions in the last iteration in [m].
    """

    drone: int
    round_id: int
    t0: float
    dt: float
    positions: Array
    velocities: Array
    accelerations: Array
    candidate: str = "full"
    certified: bool = True
    iterations: int = 0
    primal_residual: float = 0.0
    dual_residual: float = 0.0

    @property
    def fallback(self) -> bool:
        """True when this is not the round's full ADMM plan."""
        return self.candidate != "full"

    @property
    def horizon(self) -> int:
        return int(self.accelerations.shape[0])

    @property
    def t_end(self) -> float:
        return self.t0 + self.horizon * self.dt

    def sample(self, t: float) -> tuple[Array, Array, Array]:
        """Planned position [m], velocity [m/s] and acceleration [m/s^2] at time t [s].

        Between samples the motion is the exact zero-order-hold one (constant acceleration).
        Before t0 the first sample is returned; after the horizon the drone holds the last
        planned position with zero velocity and acceleration.
        """
        tau = t - self.t0
        if tau >= self.horizon * self.dt:
            return self.positions[-1].copy(), np.zeros(3), np.zeros(3)
        tau = max(tau, 0.0)
        k = min(int(tau / self.dt), self.horizon - 1)
        s = tau - k * self.dt
        a = self.accelerations[k]
        v = self.velocities[k]
        p = self.positions[k] + v * s + 0.5 * a * s * s
        return p, v + a * s, a.copy()

    def shifted(self, t0: float, max_acc: float | None = None) -> Plan:
        """This plan re-timed to start at t0 [s] (>= self.t0) and padded to its horizon.

        The padding brakes from the last planned state to rest within `max_acc` [m/s^2] per
        axis (exact zero-order hold), so the padded plan is flyable; without `max_acc` it holds
        the last position. Used as the warm start of the next replan and as a fallback.
        """
        from planner.admm.model import DoubleIntegrator, brake_inputs

        n = self.horizon
        shift = int(round((t0 - self.t0) / self.dt))
        shift = min(max(shift, 0), n)
        acc = self.accelerations[shift:]
        if max_acc is None:
            pad_u = np.zeros((shift, 3))
            pad_p = np.repeat(self.positions[-1:], shift, axis=0)
            pad_v = np.zeros((shift, 3))
        else:
            pad_u = brake_inputs(self.velocities[-1], shift, self.dt, max_acc)
            p, v = DoubleIntegrator(self.dt).simulate(
                self.positions[-1], self.velocities[-1], pad_u
            )
            pad_p, pad_v = p[1:], v[1:]
        return Plan(
            drone=self.drone,
            round_id=self.round_id,
            t0=self.t0 + shift * self.dt,
            dt=self.dt,
            positions=np.vstack([self.positions[shift:], pad_p]),
            velocities=np.vstack([self.velocities[shift:], pad_v]),
            accelerations=np.vstack([acc, pad_u]),
            candidate=self.candidate,
            certified=self.certified,
            iterations=self.iterations,
            primal_residual=self.primal_residual,
            dual_residual=self.dual_residual,
        )


@dataclass(frozen=True)
class FleetPlan:
    """The result of one replan of the whole fleet.

    Attributes:
        round_id: The request's round id.
        plans: One plan per drone, None for inactive drones.
        iterations: ADMM iterations used (the largest over agents).
        primal_residual: Largest primal residual over agents in [m].
        dual_residual: Largest dual residual over agents in [m].
        fallbacks: Drones that fly a fallback candidate (see Plan.fallback).
        uncertified: Drones that fly a plan no certificate passed (see Plan.certified).
        messages_lost: Messages between agents lost in this round (as far as the transport
            can tell; 0 when it cannot).
        wall_time: Wall time of the replan in [s].
        iteration_time: Wall time [s] the agents spent iterating, from the first one's first
            iteration to the last one's stop (None when unknown); the rest of `wall_time`
            is the round's fixed cost, which the station's iteration budget allows for.
        min_planned_separation: Smallest distance between two planned trajectories in [m],
            continuous in time (inf with fewer than two drones).
    """

    round_id: int
    plans: tuple[Plan | None, ...]
    iterations: int
    primal_residual: float
    dual_residual: float
    fallbacks: tuple[int, ...] = ()
    wall_time: float = 0.0
    min_planned_separation: float = float("inf")
    uncertified: tuple[int, ...] = ()
    messages_lost: int = 0
    iteration_time: float | None = None
