"""The distributed ADMM against a centralised solve of the same linearised problem, per round.

Flies generated scenarios on the ideal plant with the ADMM planner; after each round, the
round's linearised problem (every drone's prediction QP joined, the coupled pairs'
eta_ij(k)'(p_i(k) - p_j(k)) >= delta_ij(k), each drone's own constraints, the input box: the
agents' own data, planner/baselines/centralised.py) is solved by OSQP as one sparse QP. The flight
follows the ADMM's plans, so both solve the same problem at every round of the same
linearisation loop. One JSON line per fleet size:

    python benchmarks/bench_centralised.py [--kind random] [--sizes 5 10 25 50] [--rounds R]
                                           [--quick]

--quick (what CI runs, seconds): 3 random drones (seed 1: one coupled pair), 2 replans.

A round's linearised problem may have no solution at all (the constraint normals of a pair
whose linearisation trajectories cross turn round within the horizon, asking the pair to swap
sides faster than max_acc allows): OSQP then reports it primal infeasible, the round is left
out of the ratio (centralised_failures), and the ADMM, which cannot converge on it, runs to its
iteration cap.

Costs are sums over drones and rounds of the prediction QP's objective J(u) (no ADMM terms;
planner.baselines.cost.prediction_cost) from the round's state towards its reference.
Times are wall times [s] on one thread.

Fields (one bullet per field, or per fields described together):
- benchmark: "admm_vs_centralised".
- kind, drones, seed: the generated layout, its size and seed.
- rounds: replans.
- rounds_compared: those OSQP solved.
- centralised_failures: the others.
- ratio: cost_admm / cost_centralised (None when no round was solved).
- ratio_flown: the same for cost_flown.
- cost_admm: u = the ADMM's plan of the round (`Agent.ahead`, the prediction step's inputs
  at the last iteration; the flown plan follows it up to the next replan).
- cost_flown: u = the flown plan's inputs over the horizon (braking to rest after the replan,
  or a fallback's tail), an upper bound the centralised solve does not pay.
- cost_centralised: the joined QP's optimum (OSQP, eps 1e-6, polished).
- max_violation_m: [m] the ADMM's largest violation of the linearised constraints (one
  stopped by its iteration cap may violate them a little, and so cost less than the optimum).
- admm_s: the whole replans (start, linearise, iterations, certificate) of all agents in
  lock step.
- admm_parallel_s: the sum over rounds of the slowest agent's iterations
  (`Agent.iteration_times`: what a drone waits when each runs on its own computer).
- centralised_s: the QP build, OSQP setup (factorisation) and solve of the rounds it solved.
- centralised_build_s: the builds alone.
- centralised_failed_s: the time OSQP took to find the others infeasible.
- centralised_statuses: OSQP's statuses of those.
- replan_ms_p50.{admm,centralised}: [ms] median time of a round.
- admm_iterations_mean, osqp_iterations_mean: iterations per round.
- coupled_pairs_mean: coupled pairs per round.
- fallbacks: drone-rounds.
- python: its version.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from typing import Any, TextIO  # noqa: E402

import numpy as np  # noqa: E402

import planner.mpc  # noqa: E402
from planner.agents.fleet import FleetPlanner  # noqa: E402
from planner.baselines.centralised import build_centralised, solve_centralised  # noqa: E402
from planner.baselines.cost import prediction_cost  # noqa: E402
from planner.exceptions import SolverError  # noqa: E402
from planner.protocol.plan import FleetPlan, ReplanRequest  # noqa: E402
from planner.scenarios.generator import KINDS, generate, scenario_document  # noqa: E402
from planner.scenarios.scenario import Scenario, parse_scenario  # noqa: E402

SIZES = (5, 10, 25, 50)


def generated(kind: str, drones: int, seed: int, rounds: int | None) -> Scenario:
    """The generated scenario, cut to `rounds` replans if given, with the complete graph (the
    centralised problem couples every pair)."""
    scenario = parse_scenario(scenario_document(generate(kind, drones, seed), max_neighbours=0))
    if rounds is not None:
        period = scenario.planner.replan_period
        scenario = dataclasses.replace(scenario, duration=min(scenario.duration, rounds * period))
    return scenario


class ComparedPlanner(FleetPlanner):
    """The ADMM fleet planner that also solves each round centrally and keeps the figures."""

    eps = 1e-6

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.rounds: list[dict[str, Any]] = []

    def plan(self, request: ReplanRequest) -> FleetPlan:
        before = {i: len(a.iteration_times) for i, a in self.agents.items()}
        fp = super().plan(request)
        cfg = self.config
        active = {i: self.agents[i] for i in range(request.size) if request.is_active(i)}
        parallel = max(
            (sum(a.iteration_times[before.get(i, 0):]) for i, a in active.items()), default=0.0
        )
        record: dict[str, Any] = {
            "admm_s": fp.wall_time,
            "admm_parallel_s": parallel,
            "iterations": fp.iterations,
            "fallbacks": len(fp.fallbacks),
        }
        tick = time.perf_counter()
        qp = build_centralised(cfg, active)
        record["build_s"] = time.perf_counter() - tick
        admm_u = np.stack([active[i].ahead.accelerations for i in qp.drones])  # type: ignore[union-attr]
        record["cost_admm"] = qp.cost(admm_u)
        record["violation"] = qp.violation(admm_u)
        record["cost_flown"] = sum(
            (prediction_cost(cfg, a.p0, a.v0, a.r, fp.plans[i].accelerations)  # type: ignore[union-attr]
             for i, a in active.items()),
            0.0,
        )
        record["pairs"] = len(qp.pairs)
        tick = time.perf_counter()
        try:
            result = solve_centralised(qp, eps=self.eps)
        except SolverError as e:
            record["centralised_failed"] = e.status
            record["failed_s"] = time.perf_counter() - tick
        else:
            record["cost_centralised"] = result.cost
            record["setup_s"] = result.setup_time
            record["solve_s"] = result.solve_time
            record["osqp_iterations"] = result.iterations
        self.rounds.append(record)
        return fp


def bench(kind: str, drones: int, seed: int, rounds: int | None) -> dict[str, Any]:
    scenario = generated(kind, drones, seed, rounds)
    made: list[ComparedPlanner] = []

    def factory(*args: Any, **kwargs: Any) -> ComparedPlanner:
        planner_ = ComparedPlanner(*args, **kwargs)
        made.append(planner_)
        return planner_

    original = planner.mpc.FleetPlanner
    planner.mpc.FleetPlanner = factory  # type: ignore[misc, assignment]
    try:
        planner.mpc.fly_ideal(scenario)
    finally:
        planner.mpc.FleetPlanner = original  # type: ignore[misc]
    rows = made[0].rounds
    solved = [r for r in rows if "cost_centralised" in r]

    def total(key: str, among: list[dict[str, Any]] = solved) -> float:
        return float(sum(r[key] for r in among))

    central_s = [r["build_s"] + r["setup_s"] + r["solve_s"] for r in solved]
    return {
        "benchmark": "admm_vs_centralised",
        "kind": kind,
        "drones": drones,
        "seed": seed,
        "rounds": len(rows),
        "rounds_compared": len(solved),
        "centralised_failures": len(rows) - len(solved),
        "ratio": round(total("cost_admm") / total("cost_centralised"), 6) if solved else None,
        "ratio_flown": round(total("cost_flown") / total("cost_centralised"), 4)
        if solved else None,
        "cost_admm": round(total("cost_admm"), 2),
        "cost_flown": round(total("cost_flown"), 2),
        "cost_centralised": round(total("cost_centralised"), 2),
        "max_violation_m": round(max((r["violation"] for r in rows), default=0.0), 5),
        "admm_s": round(total("admm_s", rows), 3),
        "admm_parallel_s": round(total("admm_parallel_s", rows), 3),
        "centralised_s": round(float(sum(central_s)), 3),
        "centralised_build_s": round(total("build_s"), 3),
        "centralised_failed_s": round(sum(r.get("failed_s", 0.0) for r in rows), 3),
        "centralised_statuses": sorted({r["centralised_failed"] for r in rows
                                        if "centralised_failed" in r}),
        "replan_ms_p50": {
            "admm": round(1e3 * float(np.median([r["admm_s"] for r in rows])), 1),
            "centralised": round(1e3 * float(np.median(central_s)), 1) if solved else None,
        },
        "admm_iterations_mean": round(float(np.mean([r["iterations"] for r in rows])), 1),
        "osqp_iterations_mean": round(float(np.mean([r["osqp_iterations"] for r in solved])), 1)
        if solved else None,
        "coupled_pairs_mean": round(float(np.mean([r["pairs"] for r in rows])), 1),
        "fallbacks": int(total("fallbacks", rows)),
        "python": platform.python_version(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kind", choices=KINDS, default="random")
    parser.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rounds", type=int, default=None, help="replans per flight at most")
    parser.add_argument("--eps", type=float, default=ComparedPlanner.eps, help="OSQP tolerance")
    parser.add_argument("--quick", action="store_true",
                        help="3 random drones (seed 1: one coupled pair), 2 replans (a smoke run)")
    args = parser.parse_args()
    if args.quick:
        args.kind, args.sizes, args.rounds, args.seed = "random", [3], 2, 1
    ComparedPlanner.eps = args.eps
    out = json_lines()
    for m in args.sizes:
        print(json.dumps(bench(args.kind, m, args.seed, args.rounds)), file=out, flush=True)


def json_lines() -> TextIO:
    """The process's stdout for the JSON lines; file descriptor 1 goes to stderr instead, where
    OSQP's C code prints its notes ("Polishing not needed ...") whatever `verbose` says."""
    sys.stdout.flush()
    out = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    return out


if __name__ == "__main__":
    main()
