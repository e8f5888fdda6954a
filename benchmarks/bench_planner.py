"""Planner speed: wall time of one replan of the whole fleet, and of one agent's ADMM iteration.

Flies scenarios on the ideal plant (in-process transport, one thread, BLAS pinned to one core)
and prints one JSON line per scenario:

    python benchmarks/bench_planner.py [--repeat R] [--quick] [SCENARIO.toml ...]

Default: the seed's 5-drone scenario (N = 30, up to 45 iterations), 5 repetitions. --quick
(what CI runs, seconds): one repetition of the first 2 s (2 replans).

Fields (one bullet per field, or per fields described together):
- benchmark: "planner_replan".
- scenario, drones, horizon, max_iterations: the scenario's name, drones, N and iteration cap.
- replans: replans timed (over all repetitions).
- replan_ms.{p50,p99,max}: [ms] wall time of one replan of the whole fleet.
- agent_iteration_us.{p50,p99}: [us] one agent's ADMM iteration (its own work, no waiting).
- admm_iterations.{mean,max}: ADMM iterations per replan.
- flight_wall_s: [s] wall time of one flight.
- flight_s: [s] the flight's simulated time.
- min_separation: [m] smallest distance between two drones in the last flight (at the
  plant's samples).
- fallbacks: drone-rounds of the last flight flying a fallback.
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
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import planner.agents.fleet  # noqa: E402
from flightmath.separation import min_pairwise_distance  # noqa: E402
from planner.mpc import fly_ideal  # noqa: E402
from planner.scenarios.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


QUICK_S = 2.0
"""[s] Of the flight --quick flies."""


def bench(path: Path, repeat: int, duration: float | None = None) -> dict:
    scenario = load_scenario(path)
    if duration is not None:
        scenario = dataclasses.replace(scenario, duration=min(scenario.duration, duration))
    fly_ideal(scenario)  # warm-up: imports, QP matrices
    replan_ms: list[float] = []
    agent_us: list[float] = []
    iterations: list[int] = []
    created: list[planner.agents.fleet.FleetPlanner] = []
    original = planner.agents.fleet.FleetPlanner.__init__

    def spy(self, *args, **kwargs) -> None:  # keep the planner to read its agents' timers
        original(self, *args, **kwargs)
        created.append(self)

    planner.agents.fleet.FleetPlanner.__init__ = spy  # type: ignore[method-assign]
    tick = time.perf_counter()
    try:
        for _ in range(repeat):
            flight = fly_ideal(scenario)
            replan_ms += [fp.wall_time * 1e3 for fp in flight.fleet_plans]
            iterations += [fp.iterations for fp in flight.fleet_plans]
    finally:
        planner.agents.fleet.FleetPlanner.__init__ = original  # type: ignore[method-assign]
    total = time.perf_counter() - tick
    for fleet in created:
        for agent in fleet.agents.values():
            agent_us += [t * 1e6 for t in agent.iteration_times]
    return {
        "benchmark": "planner_replan",
        "scenario": scenario.name,
        "drones": scenario.size,
        "horizon": scenario.planner.horizon,
        "max_iterations": scenario.planner.max_iterations,
        "replans": len(replan_ms),
        "replan_ms": {
            "p50": round(float(np.median(replan_ms)), 2),
            "p99": round(float(np.percentile(replan_ms, 99)), 2),
            "max": round(float(np.max(replan_ms)), 2),
        },
        "agent_iteration_us": {
            "p50": round(float(np.median(agent_us)), 1),
            "p99": round(float(np.percentile(agent_us, 99)), 1),
        },
        "admm_iterations": {"mean": round(float(np.mean(iterations)), 1), "max": max(iterations)},
        "flight_wall_s": round(total / repeat, 3),
        "flight_s": scenario.duration,
        "min_separation": round(float(min_pairwise_distance(flight.positions).min()), 4),
        "fallbacks": sum(len(fp.fallbacks) for fp in flight.fleet_plans),
        "python": platform.python_version(),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", type=Path)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--quick", action="store_true",
                        help=f"one repetition of the first {QUICK_S:g} s (a smoke run)")
    args = parser.parse_args()
    paths = args.scenarios or [ROOT / "config" / "scenarios" / "seed_custom.toml"]
    for path in paths:
        result = bench(path, 1, QUICK_S) if args.quick else bench(path, args.repeat)
        print(json.dumps(result), flush=True)


if __name__ == "__main__":
    main()
