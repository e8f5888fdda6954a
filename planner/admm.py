"""One drone's ADMM agent (seed section 3): predict, coordinate, mediate, and certify.

The agent is transport-agnostic: each phase takes the messages it needs and returns the ones it
sends; a runner (planner/runner.py) moves them. One replan round is

    start -> Hello                      (state and linearisation trajectory)
    linearise(hellos)                   (constraint normals eta, separation schedules)
    repeat:
        predict -> Trajectory           (seed eq. 9, communicated to neighbours)
        coordinate(trajectories) -> [Copy]   (seed eq. 10 and the mediation eq. 11)
        exchange(copies) -> stop?        (final communication; consistent stopping rule)
    final -> Final                      (the candidate plan)
    check(finals) -> margins            (continuous-time certificate of each candidate)
    flood the margins over the component (`diameter` hops), then finish(margins) -> Plan

The linearisation points are fixed for the round (the previous plan shifted in time, or the
collision-ignoring initial trajectory on the first round), so each round's ADMM solves one
convex problem and its residuals really go to zero.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import time
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from planner.commands import accelerations_from_positions
from planner.config import PlannerConfig
from planner.coordination import coordinate
from planner.graph import component_of, diameter
from planner.linearisation import (
    full_effort,
    pair_normals,
    separation_floor,
    separation_schedule,
    unavoidable,
)
from planner.messages import Copy, Final, Hello, Trajectory
from planner.model import DoubleIntegrator, brake_inputs, model_for
from planner.plan import Plan, ReplanRequest
from planner.prediction import PredictionQP, PredictionResult, build_prediction, solve_prediction
from planner.safety import CERTIFICATE_TOLERANCE, plan_clearance

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

COUPLING_DISTANCE = 1.0
"""Pairs whose linearisation trajectories and collision-ignoring intents both stay further
apart than the planning separation plus this [m] are not coupled in the round's ADMM (their
plans are still certified)."""

UNSHIFTED_AFTER = 2
"""Candidate index (0 full, 1 hold, 2 tail, 3 brake) from which the next round reuses the
round's duals unshifted."""

RELAXATION = 1.6
"""ADMM over-relaxation factor alpha in (0, 2); 1 is plain ADMM."""


@functools.lru_cache(maxsize=256)
def _shared_prediction(config: PlannerConfig, n_copies: int) -> PredictionQP:
    return build_prediction(config, n_copies)


@functools.lru_cache(maxsize=256)
def _diameter(adj_bytes: bytes, m: int, component: tuple[int, ...]) -> int:
    adj = np.frombuffer(adj_bytes, dtype=bool).reshape(m, m)
    return diameter(adj, list(component))


def brake_plan(
    drone: int, round_id: int, t0: float, p0: Array, v0: Array, config: PlannerConfig
) -> Plan:
    """Stop as fast as the acceleration bound allows and hold: the fallback of last resort."""
    u = brake_inputs(v0, config.horizon, config.dt, config.max_acc)
    p, vel = DoubleIntegrator(config.dt, exact=True).simulate(p0, v0, u)
    return Plan(drone, round_id, t0, config.dt, p, vel, u, fallback=True)


class Agent:
    """The planner of drone `index`; keeps its last flown plan between rounds."""

    def __init__(self, index: int, config: PlannerConfig) -> None:
        self.index = index
        self.config = config
        self.model = model_for(config)
        self.exact = DoubleIntegrator(config.dt, exact=True)  # the plant the plan is flown on
        self._qps: dict[int, PredictionQP] = {}
        self.previous: Plan | None = None
        self.iteration_times: list[float] = []
        self._saved: dict | None = None
        self._fresh: list[tuple[int, int, float, int]] = []
        self._hist: dict[int, dict[int, float]] = {}

    # ------------------------------------------------------------------ helpers
    def _qp(self, n_copies: int) -> PredictionQP:
        if n_copies not in self._qps:
            # The matrices are shared between agents; each agent owns its OSQP solver.
            shared = _shared_prediction(self.config, n_copies)
            self._qps[n_copies] = dataclasses.replace(shared, _solver=None)
        return self._qps[n_copies]

    def _residual_table(self) -> tuple[tuple[int, int, float, int], ...]:
        """Residual entries to forward: our newest, and what we learned that has not yet
        travelled `diameter` hops."""
        out = tuple(self._fresh)
        self._fresh = []
        return out

    def _learn_residuals(self, table: Sequence[tuple[int, int, float, int]]) -> None:
        for agent, s, value, hops in table:
            hist = self._hist.setdefault(agent, {})
            if s not in hist:
                hist[s] = value
                if hops + 1 < self.diameter:
                    self._fresh.append((agent, s, value, hops + 1))

    # ------------------------------------------------------------------ phases
    def start(self, request: ReplanRequest) -> Hello:
        """Begin a round from the request's measured states."""
        i = self.index
        self.round_id = request.round_id
        self.t0 = request.t0
        self.p0 = np.asarray(request.positions[i], float)
        self.v0 = np.asarray(request.velocities[i], float)
        self.r = np.asarray(request.references[i], float)
        active = (
            np.ones(request.size, bool) if request.active is None else np.asarray(request.active)
        )
        adj = np.asarray(request.adjacency, bool) & active[None, :] & active[:, None]
        self.neighbours = [int(j) for j in np.flatnonzero(adj[i])]
        self.component = component_of(adj, i, active)
        self.diameter = _diameter(adj.tobytes(), adj.shape[0], tuple(self.component))
        self.obstacles = tuple(request.obstacles)
        self.iteration = 0
        if request.flown is not None:
            self.previous = request.flown[i]
        warm = None
        if self.previous is not None and self.previous.t_end > self.t0 + 1e-9:
            warm = self.previous.shifted(self.t0, self.config.max_acc)
        # The collision-ignoring optimum: the first round's linearisation, and the drone's
        # intent that decides which pairs must be coupled.
        intent = solve_prediction(self._qp(0), self.p0, self.v0, self.r).positions
        p_bar = warm.positions.copy() if warm is not None else intent.copy()
        p_bar[0] = self.p0
        self.p_bar = p_bar
        self.intent = intent
        return Hello(i, self.round_id, self.p0.copy(), self.v0.copy(), p_bar, intent)

    def linearise(self, hellos: Mapping[int, Hello]) -> None:
        """Fix the round's constraints from the neighbours' states and trajectories."""
        i = self.index
        cfg = self.config
        n = cfg.horizon
        self.missing = [j for j in self.neighbours if j not in hellos]
        if self.missing:
            # Planned without them, and no candidate can be certified against them.
            logger.warning("agent %d: no hello from %s in round %d", i, self.missing,
                           self.round_id)
        delta = cfg.planning_separation
        comm = [j for j in self.neighbours if j in hellos]
        self.floors: dict[int, Array] = {}
        self.coupled: list[int] = []
        horizon_time = n * cfg.dt
        if comm:
            sign = np.array([1.0 if i < j else -1.0 for j in comm])
            p_bar_nb = np.stack([hellos[j].p_bar for j in comm])
            p0_nb = np.stack([hellos[j].position for j in comm])
            v0_nb = np.stack([hellos[j].velocity for j in comm])
            # Canonical order: lower index first, so both drones of a pair compute one eta.
            d_bar = sign[:, None, None] * (self.p_bar[None] - p_bar_nb)
            d0 = sign[:, None] * (self.p0[None] - p0_nb)
            eta = pair_normals(d_bar, d0, cfg.tilt) * sign[:, None, None]
            v_rel = self.v0[None] - v0_nb
            d0_own = self.p0[None] - p0_nb
            eta0 = eta[:, 0]
            relaxed = unavoidable(
                d0_own, v_rel, cfg.min_separation, full_effort(d0_own, cfg.max_acc),
                horizon_time,
            )
            floor = separation_floor(
                d0_own, eta0, v_rel, cfg.min_separation, cfg.max_acc, cfg.dt, n, relaxed
            )
            self.floors = {j: floor[k] for k, j in enumerate(comm)}
            # Only pairs whose linearisation trajectories come near each other are coupled
            # in the ADMM; the certificate still checks every communicating pair.
            intent_nb = np.stack([hellos[j].intent for j in comm])
            closest = np.minimum(
                np.linalg.norm(d_bar, axis=-1).min(axis=1),
                np.linalg.norm(self.intent[None] - intent_nb, axis=-1).min(axis=1),
            )
            near = closest <= delta + COUPLING_DISTANCE
            keep = np.flatnonzero(near)
            self.coupled = [comm[k] for k in keep]
            self.eta = eta[keep, 1:]
            self.delta = separation_schedule(
                d0_own[keep], eta0[keep], v_rel[keep], delta, cfg.min_separation,
                cfg.max_acc, cfg.dt, n, relaxed[keep],
            )[:, 1:]
            self.w_to = p_bar_nb[keep, 1:].copy()
            self.p_nb = p_bar_nb[keep, 1:].copy()
        else:
            self.eta = np.zeros((0, n, 3))
            self.delta = np.zeros((0, n))
            self.w_to = np.zeros((0, n, 3))
            self.p_nb = np.zeros((0, n, 3))
        m = len(self.coupled)
        q = len(self.obstacles)
        if q:
            o = np.stack([ob.positions[: n + 1] for ob in self.obstacles])
            d_bar = self.p_bar[None] - o
            d0 = self.p0[None] - o[:, 0]
            v_rel = self.v0[None] - (o[:, 1] - o[:, 0]) / cfg.dt
            eta_o = pair_normals(d_bar, d0, cfg.tilt)
            self.eta_o = eta_o[:, 1:]
            e0 = eta_o[:, 0]
            half = 0.5 * cfg.max_acc  # only this drone can move away
            relaxed_o = unavoidable(
                d0, v_rel, cfg.min_separation, full_effort(d0, cfg.max_acc, movers=1),
                horizon_time,
            )
            self.delta_o = separation_schedule(
                d0, e0, v_rel, delta, cfg.min_separation, half, cfg.dt, n, relaxed_o
            )[:, 1:]
            self.floor_o = separation_floor(
                d0, e0, v_rel, cfg.min_separation, half, cfg.dt, n, relaxed_o
            )
            self.o = o
        self.alone = m == 0 and q == 0
        self.w = self.p_bar[1:].copy()
        self.lam = np.zeros((n, 3))
        self.lam_to = np.zeros((m, n, 3))
        self.w_from = np.repeat(self.p_bar[None, 1:], m, axis=0)
        self.lam_from = np.zeros((m, n, 3))
        self._warm_duals()
        self.qp = self._qp(0 if self.alone else 1 + m)
        self._hist = {}
        self._fresh = []
        self._active: npt.NDArray[np.bool_] | None = None
        self.primal = self.dual = 0.0

    def _warm_duals(self) -> None:
        """Start from the previous round's duals, shifted in time like the plan.

        Both drones of a pair shift by the same number of steps, so the duals each holds of
        the other stay consistent; a new neighbour starts from zero.
        """
        saved = self._saved
        if saved is None or saved["round_id"] >= self.round_id:
            return
        if self.previous is None or self.previous.round_id != saved["round_id"]:
            return  # the duals belong to a plan that is not the one being flown
        shift = int(round((self.t0 - saved["t0"]) / self.config.dt))
        if not 0 < shift < self.config.horizon:
            return
        if saved.get("choice", 0) >= UNSHIFTED_AFTER:
            # The fleet did not fly that round's plans: the new round's problem is the old one
            # again, not its continuation, so the duals are reused as they were.
            shift = 0

        def shifted(x: Array) -> Array:
            if shift == 0:
                return x.copy()
            return np.concatenate([x[shift:], np.repeat(x[-1:], shift, axis=0)], axis=0)

        self.lam = shifted(saved["lam"])
        for k, j in enumerate(self.coupled):
            if j in saved["lam_to"]:
                self.lam_to[k] = shifted(saved["lam_to"][j])
            if j in saved["lam_from"]:
                self.lam_from[k] = shifted(saved["lam_from"][j])

    def _save_duals(self) -> None:
        self._saved = {
            "round_id": self.round_id,
            "t0": self.t0,
            "lam": self.lam.copy(),
            "lam_to": {j: self.lam_to[k].copy() for k, j in enumerate(self.coupled)},
            "lam_from": {j: self.lam_from[k].copy() for k, j in enumerate(self.coupled)},
        }

    def predict(self) -> Trajectory:
        """Prediction step (seed eq. 9): the drone's own dynamically feasible trajectory."""
        self._tick = time.perf_counter()
        rho = self.config.rho
        if self.alone:
            S = None
        else:
            S = self.lam - rho * self.w
            if self.coupled:
                S = S + (self.lam_from - rho * self.w_from).sum(axis=0)
        guess = self.pred.u if self.iteration > 0 else None
        self.pred: PredictionResult = solve_prediction(
            self.qp, self.p0, self.v0, self.r, S, guess
        )
        msg = Trajectory(
            self.index, self.round_id, self.iteration, self.pred.positions[1:],
            self._residual_table(),
        )
        self._elapsed = time.perf_counter() - self._tick
        return msg

    def coordinate(self, trajectories: Mapping[int, Trajectory]) -> list[Copy]:
        """Coordination (seed eq. 10) and mediation (eq. 11); returns the copies to send."""
        tick = time.perf_counter()
        rho = self.config.rho
        for traj in trajectories.values():
            self._learn_residuals(traj.residuals)
        if self.alone:
            # Nothing to coordinate with: the prediction is final at once.
            self.w = self.pred.positions[1:]
            self.primal = self.dual = 0.0
            self._hist.setdefault(self.index, {})[self.iteration] = 0.0
            self._fresh.append((self.index, self.iteration, 0.0, 0))
            self._elapsed += time.perf_counter() - tick
            return []
        for k, j in enumerate(self.coupled):
            msg = trajectories.get(j)
            if msg is not None:
                self.p_nb[k] = msg.positions
        # Over-relaxation (Boyd et al. 3.4.3): the coordination and mediation steps see
        # alpha * p + (1 - alpha) * w_old in place of p.
        alpha = RELAXATION
        p = alpha * self.pred.positions[1:] + (1.0 - alpha) * self.w
        p_nb = alpha * self.p_nb + (1.0 - alpha) * self.w_to
        a = p + self.lam / rho
        b = p_nb + self.lam_to / rho
        if self.obstacles:
            res = coordinate(a, b, self.eta, self.delta, self.eta_o, self.o[:, 1:], self.delta_o,
                             guess=self._active)
        else:
            res = coordinate(a, b, self.eta, self.delta, guess=self._active)
        self._active = res.mu > 0
        dual = float(np.abs(res.w - self.w).max())
        if self.coupled:
            dual = max(dual, float(np.abs(res.w_to - self.w_to).max()))
        self.w, self.w_to = res.w, res.w_to
        self.lam = self.lam + rho * (p - self.w)
        self.lam_to = self.lam_to + rho * (p_nb - self.w_to)
        gap = self.pred.positions[1:] - self.w
        gap_to = self.p_nb - self.w_to
        primal = float(np.abs(gap).max())
        if self.coupled:
            primal = max(primal, float(np.abs(gap_to).max()))
        self.primal, self.dual = primal, dual
        self._hist.setdefault(self.index, {})[self.iteration] = max(primal, dual)
        self._fresh.append((self.index, self.iteration, max(primal, dual), 0))
        out = [
            Copy(self.index, j, self.round_id, self.iteration, self.w_to[k], self.lam_to[k])
            for k, j in enumerate(self.coupled)
        ]
        self._elapsed += time.perf_counter() - tick
        return out

    def exchange(self, copies: Mapping[int, Copy]) -> bool:
        """Final communication: take w_{j->i} and lambda_{j->i}; True when the round stops.

        Every agent of a component stops at the same iteration: after iteration t when all of
        the component's residuals of iteration t - diameter are below the tolerance (those
        are exactly what has reached everyone by then), or at the iteration cap.
        """
        tick = time.perf_counter()
        for k, j in enumerate(self.coupled):
            msg = copies.get(j)
            if msg is not None:
                self.w_from[k] = msg.w
                self.lam_from[k] = msg.lam
        t = self.iteration
        stop = t + 1 >= self.config.max_iterations
        s = t - self.diameter
        if not stop and s >= 0:
            tol = self.config.tolerance
            stop = all(self._hist.get(l, {}).get(s, math.inf) < tol for l in self.component)
        self.iteration += 1
        if stop:
            self._save_duals()
        self.iteration_times.append(self._elapsed + time.perf_counter() - tick)
        return stop

    def final(self) -> Final:
        """The candidate plans: the full plan; the same until the next replan followed by
        braking to a stop (so a round that did not converge can still make safe progress); the
        previous plan's tail; braking now. Each is certified separately.

        The full plan's inputs are the prediction's u (default) or the seed's second
        difference of w, clipped to the box; both are rolled out on the exact model from the
        measured state.
        """
        cfg = self.config
        if cfg.commands == "coordination":
            w = np.vstack([self.p0, self.w])
            u = np.clip(accelerations_from_positions(w, cfg.dt), -cfg.max_acc, cfg.max_acc)
        else:
            u = self.pred.u
        p, v = self.exact.simulate(self.p0, self.v0, u)
        k = min(cfg.steps_per_replan, cfg.horizon)
        u_hold = u.copy()
        u_hold[k:] = brake_inputs(v[k], cfg.horizon - k, cfg.dt, cfg.max_acc)
        p_hold, v_hold = self.exact.simulate(self.p0, self.v0, u_hold)
        tail = self._tail_plan = self._tail()
        brake = brake_plan(self.index, self.round_id, self.t0, self.p0, self.v0, cfg)
        self.candidates = (
            (p, v, u), (p_hold, v_hold, u_hold),
            (tail.positions, tail.velocities, tail.accelerations),
            (brake.positions, brake.velocities, brake.accelerations),
        )
        return Final(self.index, self.round_id, *self.candidates)

    def _tail(self) -> Plan:
        """The first fallback candidate: the previous plan's tail (padded by braking), or
        braking now when there is none left."""
        cfg = self.config
        if self.previous is not None and self.previous.t_end > self.t0 + 1e-9:
            return self.previous.shifted(self.t0, cfg.max_acc)
        return brake_plan(self.index, self.round_id, self.t0, self.p0, self.v0, cfg)

    def check(self, finals: Mapping[int, Final]) -> tuple[float, ...]:
        """One margin [m] per candidate (full, hold, tail, brake): the smallest excess of the
        continuous-time distance over the required one, against every neighbour's same
        candidate and every obstacle. A candidate is certified when its margin is >= 0
        (-inf: it cannot be judged, e.g. a neighbour's plan is missing)."""
        return tuple(self._margin(k, finals) for k in range(len(self.candidates)))

    def _margin(self, option: int, finals: Mapping[int, Final]) -> float:
        p, v, u = self.candidates[option]
        dt = self.config.dt
        if self.missing:
            return -math.inf
        if not (np.isfinite(p).all() and np.isfinite(u).all()):
            logger.warning("agent %d: non-finite plan in round %d", self.index, self.round_id)
            return -math.inf
        missing = [j for j in self.neighbours if j not in finals]
        if missing:
            logger.warning("agent %d: no final plan from %s in round %d",
                           self.index, missing, self.round_id)
            return -math.inf
        margin = math.inf
        if self.neighbours:
            others = [finals[j].option(option) for j in self.neighbours]
            gap = plan_clearance(
                p[None], v[None], u[None],
                np.stack([o[0] for o in others]),
                np.stack([o[1] for o in others]),
                np.stack([o[2] for o in others]),
                dt,
            )  # (neighbours, N)
            floor = np.stack([self.floors[j] for j in self.neighbours])
            margin = min(margin, float((gap - floor).min()))
        for k in range(len(self.obstacles)):
            o = self.o[k]
            ov = np.vstack([np.diff(o, axis=0) / dt, np.zeros((1, 3))])
            gap = plan_clearance(p, v, u, o, ov, np.zeros_like(u), dt)
            margin = min(margin, float((gap - self.floor_o[k]).min()))
        return margin

    def finish(self, margins: Sequence[float]) -> Plan:
        """The plan to fly: the first certified candidate of (full, hold, tail, brake); when
        none is, the one with the largest margin (logged). All but the full plan are reported
        as fallbacks.

        Every agent of a component has the same margins (the component's smallest, flooded),
        so the whole component flies candidates of the same kind, judged against each other.
        """
        cfg = self.config
        certified = [k for k, margin in enumerate(margins) if margin >= -CERTIFICATE_TOLERANCE]
        if certified:
            choice = certified[0]
        else:
            # Ties (e.g. nothing could be judged: all -inf) go to the more cautious candidate.
            choice = max(range(len(margins)), key=lambda k: (margins[k], k))
            logger.warning(
                "agent %d: no certified plan in round %d; flying candidate %d (margin %.3f m)",
                self.index, self.round_id, choice, margins[choice],
            )
        p, v, u = self.candidates[choice]
        if self._saved is not None and self._saved["round_id"] == self.round_id:
            self._saved["choice"] = choice
        t0 = self._tail_plan.t0 if choice == 2 else self.t0
        plan = Plan(
            self.index, self.round_id, t0, cfg.dt, p, v, u,
            fallback=choice != 0,
            iterations=self.iteration,
            primal_residual=self.primal,
            dual_residual=self.dual,
        )
        self.previous = plan
        return plan
