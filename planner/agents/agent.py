"""One drone's ADMM agent (seed section 3): predict, coordinate, mediate, and certify.

The agent is transport-agnostic: each phase takes the messages it needs and returns the ones it
sends; a runner (planner/agents/runner.py) moves them. One replan round is

    start -> Hello                      (state and linearisation trajectory)
    linearise(hellos)                   (constraint normals eta, separation schedules)
    repeat:
        predict -> Trajectory           (seed eq. 9, communicated to neighbours)
        coordinate(trajectories) -> Copies   (seed eq. 10 and the mediation eq. 11)
        exchange(copies) -> stop?        (final communication; consistent stopping rule)
    final -> Final                      (the candidate plans)
    check(finals) -> margins            (planner/safety/certificate.py: decided by this drone alone)
    finish(margins) -> Plan

The linearisation points are fixed for the round (the previous plan shifted in time, or the
collision-ignoring initial trajectory on the first round), so each round's ADMM solves one
convex problem and its residuals really go to zero.

Only the neighbours of the round's graph exchange messages, and any message may be lost; what
every drone knows without one (planner/safety/commitment.py) keeps every other pair safe: the plan
avoids the neighbours' committed plans and keeps to its side of the separating planes of the
drones it does not talk to, and the certificate accepts only what is safe whatever the others
choose. A lost Hello is rebuilt from the request; a lost Trajectory or Copies leaves the last one
in use; a lost Final makes that neighbour count as not talking.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from planner.admm.area_rows import AreaRows, area_rows, joined
from planner.admm.commands import accelerations_from_positions
from planner.admm.coordination import CoordinationResult, Projection, coordinate_many
from planner.admm.duals import DualMemory
from planner.admm.model import DoubleIntegrator, model_for, round_config
from planner.admm.prediction import (
    PredictionCall,
    PredictionQP,
    PredictionResult,
    RoundTerms,
    own_prediction,
    solve_prediction,
    solve_predictions,
)
from planner.admm.stopping import StoppingRule
from planner.agents.coupling import couple, rebuilt_hello
from planner.agents.pacing import paced
from planner.agents.progress import Progress, shared_target, step_aside
from planner.agents.round_constraints import Avoidance, round_constraints
from planner.agents.warm_start import WarmStarts
from planner.config import PlannerConfig
from planner.graph import neighbourhood
from planner.protocol.messages import Copies, Final, Hello, Trajectory
from planner.protocol.plan import Plan, ReplanRequest
from planner.safety import certificate
from planner.safety.candidates import commit, tail_plan
from planner.safety.commitment import Motion, committed_for, final_motion

logger = logging.getLogger(__name__)

Array = npt.NDArray[np.float64]

RELAXATION = 1.6
"""ADMM over-relaxation factor alpha in (0, 2); 1 is plain ADMM."""


class Agent:
    """The planner of drone `index`; keeps its last flown plan between rounds."""

    def __init__(self, index: int, config: PlannerConfig) -> None:
        self.index = index
        self.config = config
        self.model = model_for(config)
        self.exact = DoubleIntegrator(config.dt, exact=True)  # the plant the plan is flown on
        self._qps: dict[tuple[int, PlannerConfig], PredictionQP] = {}
        self.weights = config  # the settings whose weights this round plans with
        self.previous: Plan | None = None
        self.progress = Progress()  # the corridor leg, rounds stuck and idle
        self.area: AreaRows | None = None
        self.warm = WarmStarts()  # the last few full plans past the replan
        self.iteration_times: list[float] = []
        self.duals = DualMemory()
        self.blocking: list[int] = []  # drones whose committed plan our last full plan failed
        self.avoidance = Avoidance()  # the drones whose committed plans blocked us lately
        self._stop_by: float | None = None  # time.monotonic() [s] to stop iterating by
        self.iteration_span: tuple[float, float] | None = None
        """time.monotonic() [s] of this round's first iteration and of its stop (at final)."""

    @property
    def ahead(self) -> Plan | None:
        """The ADMM's full plan of the last round, past the replan (not braking)."""
        return self.warm.latest

    # ------------------------------------------------------------------ helpers
    def _qp(self, n_copies: int, weights: PlannerConfig | None = None) -> PredictionQP:
        """The prediction QP with `n_copies` copies and the round's weights (`weights`, by
        default this round's own: planner/admm/model.py `round_config`)."""
        cfg = weights or self.weights
        if (n_copies, cfg) not in self._qps:  # the matrices shared, the solver ours
            self._qps[n_copies, cfg] = own_prediction(cfg, n_copies)
        return self._qps[n_copies, cfg]

    # ------------------------------------------------------------------ phases
    def start(self, request: ReplanRequest) -> Hello:
        """Begin a round from the request's measured states."""
        i = self.index
        self.request = request
        self.round_id = request.round_id
        self.t0 = request.t0
        self.p0 = np.asarray(request.positions[i], float)
        self.v0 = np.asarray(request.velocities[i], float)
        self.r = np.asarray(request.references[i], float)
        self.progress.follow(self.p0, self.v0, self.r, self.config)
        self.weights = round_config(self.config, self.p0, self.v0, self.r)
        self.neighbours, self.component, self.diameter = neighbourhood(
            request.adjacency, i, request.active, request.components, request.diameters)
        self.obstacles = tuple(request.obstacles)
        self.iteration = 0
        self.iteration_span = None
        budget = request.iteration_budget
        self._stop_by = None if budget is None else time.monotonic() + budget
        if request.flown is not None:
            self.previous = request.flown[i]
        self.committed = committed_for(request, self.config)
        # The seed's no-communication demonstration ignores the others altogether.
        self.others = [] if request.independent else [j for j in self.committed if j != i]
        warm = self.warm.linearisation(self.previous, self.t0, self.config.max_acc)
        if self.committed.failsafes and self.others:
            self.r = paced(self.committed, i, self.others, self.p0, self.r, self.config)
        # The flight area's rows of every prediction this round (planner/admm/area_rows.py).
        cfg = self.config
        self._world_rows = area_rows(cfg, cfg.world, self.p0, self.v0, self.progress.leg,
                                     self.progress.width)
        self.area = self._world_rows
        # The collision-ignoring optimum: the first round's linearisation, and the drone's
        # intent that decides which pairs must be coupled.
        intent = solve_prediction(self._qp(0), self.p0, self.v0, self.r,
                                  area=self.area).positions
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
        self.rebuilt = [j for j in self.neighbours if j not in hellos]
        if self.rebuilt:
            logger.debug("agent %d: hello from %s rebuilt in round %d", i, self.rebuilt,
                         self.round_id)
            hellos = {**hellos, **{
                j: rebuilt_hello(self.request, j, self._qp(0, round_config(
                    cfg, self.request.positions[j], self.request.velocities[j],
                    self.request.references[j])),
                    self.committed[j], self.t0)
                for j in self.rebuilt
            }}
        coupling = couple(i, cfg, self.p0, self.v0, self.p_bar, self.intent, hellos,
                          self.neighbours, self.request.braking or (),
                          self.request.pair_margins(i, self.neighbours))
        self.coupled = list(coupling.coupled)
        self.eta, self.delta = coupling.eta, coupling.delta
        self.w_to, self.p_nb = coupling.p_bar.copy(), coupling.p_bar.copy()
        self._fixed_constraints()
        m = len(self.coupled)
        self.alone = m == 0 and self.fixed.o.shape[0] == 0
        self.w = self.p_bar[1:].copy()
        self.lam = np.zeros((n, 3))
        self.lam_to = np.zeros((m, n, 3))
        self.w_from = np.repeat(self.p_bar[None, 1:], m, axis=0)
        self.lam_from = np.zeros((m, n, 3))
        self.duals.warm(
            self.round_id, self.t0, None if self.previous is None else self.previous.round_id,
            cfg.dt, n, self.lam, self.lam_to, self.lam_from, self.coupled,
        )
        self.qp = self._qp(0 if self.alone else 1 + m)
        self._terms = RoundTerms()  # this round's QP, state, reference and rows are fixed
        self.stopping = StoppingRule(self.index, self.component, self.diameter, cfg.tolerance)
        self._active: npt.NDArray[np.bool_] | None = None
        self.primal = self.dual = 0.0
        self._iterating_from = time.monotonic()

    def _fixed_constraints(self) -> None:
        """Lost vehicles, neighbours' committed plans that blocked us, separating planes
        (planner/agents/round_constraints.py), and the certifier of the round's plans."""
        avoided = self.avoidance.update(self.blocking, self.round_id)
        self.fixed, rows = round_constraints(
            self.index, self.config, self.committed, self.others, self.neighbours, avoided,
            self.p0, self.v0, self.p_bar, self.intent, self.obstacles, self.request.margins)
        self.certifier = certificate.Certifier(
            self.index, self.config, self.committed, self.others, self.fixed.lost,
            self.request.pair_margins(self.index, self.others),
        )
        self.area = joined(self._world_rows, rows)

    def predict(self) -> Trajectory:
        """Prediction step (seed eq. 9): the drone's own dynamically feasible trajectory."""
        call = self.prediction_call()
        tick = time.perf_counter()
        result = solve_predictions([call])[0]
        return self.predicted(result, time.perf_counter() - tick)

    def prediction_call(self) -> PredictionCall:
        """The first half of `predict`: this iteration's prediction QP (`solve_predictions`
        may solve several agents' at once)."""
        tick = time.perf_counter()
        rho = self.config.rho
        if self.alone:
            S = None
        else:
            S = self.lam - rho * self.w
            if self.coupled:
                S = S + (self.lam_from - rho * self.w_from).sum(axis=0)
        guess = self.pred.u if self.iteration > 0 else None
        self._elapsed = time.perf_counter() - tick
        return PredictionCall(self.qp, self.p0, self.v0, self.r, S, guess, self.area,
                              self._terms)

    def predicted(self, result: PredictionResult, solve_time: float = 0.0) -> Trajectory:
        """The second half of `predict`: keep the solution, and the Trajectory to send.
        `solve_time` [s] is this agent's share of the solve (for `iteration_times`)."""
        tick = time.perf_counter()
        self.pred = result
        msg = Trajectory(
            self.index, self.round_id, self.iteration, self.pred.positions[1:],
            self.stopping.table(self.iteration),
        )
        self._elapsed += solve_time + time.perf_counter() - tick
        return msg

    def coordinate(self, trajectories: Mapping[int, Trajectory]) -> Copies | None:
        """Coordination (seed eq. 10) and mediation (eq. 11); returns the copies to send."""
        problem = self.projection(trajectories)
        if problem is None:
            return None
        tick = time.perf_counter()
        res = coordinate_many([problem])[0]
        return self.mediate(res, time.perf_counter() - tick)

    def projection(self, trajectories: Mapping[int, Trajectory]) -> Projection | None:
        """The first half of `coordinate`: take the neighbours' trajectories and build the
        coordination QP (None when there is nothing to coordinate with: the prediction is
        then final at once). `coordinate_many` may solve several agents' at once."""
        tick = time.perf_counter()
        rho = self.config.rho
        for traj in trajectories.values():
            self.stopping.learn(traj.converged)
        if self.alone:
            self.w = self.pred.positions[1:]
            self.primal = self.dual = 0.0
            self.stopping.record(self.iteration, 0.0)
            self._elapsed += time.perf_counter() - tick
            return None
        for k, j in enumerate(self.coupled):
            msg = trajectories.get(j)
            if msg is not None:
                self.p_nb[k] = msg.positions
        # Over-relaxation (Boyd et al. 3.4.3): the coordination and mediation steps see
        # alpha * p + (1 - alpha) * w_old in place of p.
        alpha = RELAXATION
        self._p = alpha * self.pred.positions[1:] + (1.0 - alpha) * self.w
        self._p_nb = alpha * self.p_nb + (1.0 - alpha) * self.w_to
        a = self._p + self.lam / rho
        b = self._p_nb + self.lam_to / rho
        self._elapsed += time.perf_counter() - tick
        if self.fixed.o.shape[0]:
            return Projection(a, b, self.eta, self.delta, self.fixed.eta, self.fixed.o,
                              self.fixed.delta, self._active)
        return Projection(a, b, self.eta, self.delta, guess=self._active)

    def mediate(self, res: CoordinationResult, solve_time: float = 0.0) -> Copies | None:
        """The second half of `coordinate`: the multipliers' update from the projection's
        solution, the residuals, and the copies to send (`solve_time` as in `predicted`)."""
        tick = time.perf_counter()
        rho = self.config.rho
        p, p_nb = self._p, self._p_nb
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
        self.stopping.record(self.iteration, max(primal, dual))
        out = None
        if self.coupled:  # the coupled drones are ascending, as a bundle's receivers must be
            out = Copies(self.index, self.round_id, self.iteration, tuple(self.coupled),
                         self.w_to, self.lam_to)
        self._elapsed += solve_time + time.perf_counter() - tick
        return out

    def exchange(self, copies: Mapping[int, Copies]) -> bool:
        """Final communication: take w_{j->i} and lambda_{j->i}; True when the round stops
        (planner/admm/stopping.py: the whole component at one iteration)."""
        tick = time.perf_counter()
        for k, j in enumerate(self.coupled):
            msg = copies.get(j)
            row = None if msg is None else msg.row(self.index)
            if msg is not None and row is not None:
                self.w_from[k] = msg.w[row]
                self.lam_from[k] = msg.lam[row]
        stop = self.stopping.stop_after(self.iteration, self.config.max_iterations) or (
            self._stop_by is not None and time.monotonic() >= self._stop_by
        )
        self.iteration += 1
        if stop:
            self.duals.save(self.round_id, self.t0, self.lam, self.lam_to, self.lam_from,
                            self.coupled)
        self.iteration_times.append(self._elapsed + time.perf_counter() - tick)
        return stop

    def final(self) -> Final:
        """The plan this drone commits to (planner/safety/candidates.py), the one its neighbours
        certify against (its other candidate, the committed plan's tail, every drone knows).

        Its inputs are the prediction's u (default) or the seed's second difference of w,
        clipped to the box; both are rolled out on the exact model from the measured state.
        """
        self.iteration_span = (self._iterating_from, time.monotonic())
        cfg = self.config
        if cfg.commands == "coordination":
            w = np.vstack([self.p0, self.w])
            u = np.clip(accelerations_from_positions(w, cfg.dt), -cfg.max_acc, cfg.max_acc)
        else:
            u = self.pred.u
        p, v = self.exact.simulate(self.p0, self.v0, u)
        self.warm.keep(Plan(self.index, self.round_id, self.t0, cfg.dt, p, v, u))

        self.blocking = []

        def margin(plan: Motion) -> float:
            # The drones whose committed plans block the full plan are planned around in
            # the next rounds (even when a shorter commitment gets past them now).
            return float(self.certifier.before_finals([plan], self.neighbours, self.blocking)[0])

        def margins(plans: list[Motion]) -> Array:
            return self.certifier.before_finals(plans, self.neighbours)

        checked = self.others or self.certifier.checks_world
        self.full, self.short, _ = commit(self.p0, self.v0, u, cfg,
                                          margin if checked else None, margins,
                                          self.committed.failsafes)
        shared = shared_target(self.index, self.request.references, self.request.active,
                               cfg.min_separation)
        if self.progress.jammed(self.short, shared):
            # Stuck at rest for rounds: step aside, if that is safe.
            aside = step_aside(self.p0, self.v0, self.r, self.committed, self.others, cfg,
                               self._qp(0), self.area, margins)
            if aside is not None:
                self.full, self.short = aside, True
                self.progress.idle = 0
        return Final(self.index, self.round_id, *self.full_arrays)

    @property
    def full_arrays(self) -> tuple[Array, Array, Array]:
        return self.full.positions, self.full.velocities, self.full.accelerations

    def check(self, finals: Mapping[int, Final]) -> tuple[float, ...]:
        """One margin [m] per candidate (full, tail), >= 0 when certified
        (planner/safety/certificate.py); a neighbour whose Final is missing counts as not
        talking."""
        theirs = {j: final_motion(f) for j, f in finals.items()
                  if j in self.committed and j != self.index}
        self.missing_finals = [j for j in self.neighbours if j not in theirs]
        blocking: list[int] = []
        margins = self.certifier.margins(self.full, theirs, blocking=blocking,
                                         neighbours=self.neighbours)
        self.blocking = sorted(set(self.blocking) | set(blocking))
        return margins

    def finish(self, margins: Sequence[float]) -> Plan:
        """The plan to fly: the full plan if certified, else the committed plan's tail; when
        neither is (only a lost vehicle can cause it), the one with the larger margin, flown
        as an uncertified plan and logged. The tail is a fallback."""
        cfg = self.config
        choice, certified = certificate.choose(margins)
        if not certified:
            logger.warning(
                "agent %d: no certified plan in round %d; flying %s (margin %.3f m)",
                self.index, self.round_id, certificate.CANDIDATES[choice], margins[choice],
            )
        if choice == certificate.TAIL:
            tail = tail_plan(self.previous, self.index, self.round_id, self.t0, self.p0,
                             self.v0, cfg)
            t0, p, v, u = tail.t0, tail.positions, tail.velocities, tail.accelerations
            self.duals.fell_back(self.round_id)
        else:
            t0 = self.t0
            p, v, u = self.full_arrays
        self.progress.planned(choice == certificate.TAIL or self.short)
        plan = Plan(
            self.index, self.round_id, t0, cfg.dt, p, v, u,
            candidate="short" if choice == certificate.FULL and self.short
            else certificate.CANDIDATES[choice],
            certified=certified,
            iterations=self.iteration,
            primal_residual=self.primal,
            dual_residual=self.dual,
        )
        self.previous = plan
        return plan

