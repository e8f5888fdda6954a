"""What the failsafe-consistent certificate costs: time to goals, fallbacks, separation and
replan time of scenarios on the ideal plant, or of `swarm-gcs sim` runs already written.

    python benchmarks/bench_envelope.py plan [SCENARIO.toml ...] [--set KEY=VALUE ...]
    python benchmarks/bench_envelope.py sim SCENARIO.toml RUN_DIR [--set KEY=VALUE ...]
    python benchmarks/bench_envelope.py --quick     # seed_custom's first 2 s, "simulator"

One JSON line per scenario or run. Time to goals [s] is the first time from which every drone
stays within the scenario's goal tolerance to the end (null when some drone never settles).
Default scenarios: seed_custom, circle8_swap, sphere24_swap. Run it under the shared lock
(flock /tmp/swarm-flight.lock ...): replan times measured on a busy machine mean nothing.
Give `--set failsafe.kind=simulator` (or "px4") for the envelopes, and compare with the
default "none" (the certificate without the vehicles' failsafes).

Fields of a plan row:
- benchmark: "envelope_plan"
- scenario, overrides: the scenario's name and the --set overrides
- time_to_goals_s: [s] or null
- fallbacks, uncertified: drone-rounds that flew their tail, and that were not certified
- min_separation: [m] the smallest distance of any pair on the ideal plant (100 Hz samples)
- replan_ms_p50, replan_ms_max: [ms] wall time of the fleet's replans

A sim row has benchmark "envelope_sim", run, scenario, time_to_goals_s, reached, drones,
max_goal_error, fallbacks, uncertified, min_separation (the truth's), violations,
replan_ms_p50 and deadline_misses.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from flightmath.separation import min_pairwise_distance  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ("seed_custom", "circle8_swap", "sphere24_swap")


def time_to_goals(t: npt.ArrayLike, positions: npt.ArrayLike, goals: npt.ArrayLike,
                  tolerance: float) -> float | None:
    """[s] The first sample time from which every drone stays within `tolerance` [m] of its
    goal to the end; None when some drone is outside it at the last sample."""
    times = np.asarray(t, float)
    error = np.linalg.norm(np.asarray(positions, float) - np.asarray(goals, float)[None], axis=-1)
    outside = np.flatnonzero((error > tolerance).any(axis=1))
    if outside.size == 0:
        return float(times[0])
    if outside[-1] == times.size - 1:
        return None
    return float(times[outside[-1] + 1])


def plan_case(path: Path, overrides: list[str]) -> dict:
    from planner.mpc import fly_ideal
    from planner.scenarios.scenario import load_scenario

    scenario = load_scenario(path, overrides=overrides)
    flight = fly_ideal(scenario)
    replan_ms = [fp.wall_time * 1e3 for fp in flight.fleet_plans]
    return {
        "benchmark": "envelope_plan",
        "scenario": scenario.name,
        "overrides": overrides,
        "time_to_goals_s": time_to_goals(flight.t, flight.positions, scenario.goals(),
                                         scenario.goal_tolerance),
        "fallbacks": sum(len(fp.fallbacks) for fp in flight.fleet_plans),
        "uncertified": sum(len(fp.uncertified) for fp in flight.fleet_plans),
        "min_separation": round(float(min_pairwise_distance(flight.positions).min()), 4),
        "replan_ms_p50": round(float(np.median(replan_ms)), 2),
        "replan_ms_max": round(float(np.max(replan_ms)), 2),
    }


def sim_case(scenario_path: Path, run: Path, overrides: list[str]) -> dict:
    from planner.scenarios.scenario import load_scenario

    scenario = load_scenario(scenario_path, overrides=overrides)
    summary = json.loads((run / "summary.json").read_text())
    rows = np.loadtxt(run / "trajectories.csv", delimiter=",", skiprows=1)
    m = int(summary["drones"])
    t = rows[::m, 0]
    positions = rows[:, 2:5].reshape(-1, m, 3)
    return {
        "benchmark": "envelope_sim",
        "run": str(run),
        "scenario": summary["scenario"],
        "time_to_goals_s": time_to_goals(t, positions, scenario.goals(), scenario.goal_tolerance),
        "reached": int(sum(summary["reached"])),
        "drones": m,
        "max_goal_error": round(float(np.max(summary["goal_error"])), 3),
        "fallbacks": summary["fallbacks"],
        "uncertified": summary["uncertified"],
        "min_separation": round(float(summary["min_separation"]), 4),
        "violations": summary["violations"],
        "replan_ms_p50": round(1e3 * float(summary["plan_time_s"]["p50"]), 2),
        "deadline_misses": summary.get("deadline_misses"),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", nargs="?", default="plan", choices=("plan", "sim"))
    parser.add_argument("paths", nargs="*", type=Path)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--quick", action="store_true", help="seed_custom's first 2 s only")
    args = parser.parse_intermixed_args()
    if args.quick:
        args.mode, args.paths = "plan", [ROOT / "config" / "scenarios" / "seed_custom.toml"]
        args.overrides = ["failsafe.kind=simulator", *args.overrides, "duration=2.0"]
    if args.mode == "plan":
        paths = args.paths or [ROOT / "config" / "scenarios" / f"{n}.toml" for n in DEFAULT]
        for path in paths:
            print(json.dumps(plan_case(path, args.overrides)), flush=True)
    else:
        if len(args.paths) != 2:
            parser.error("sim takes the scenario file and the run directory")
        print(json.dumps(sim_case(args.paths[0], args.paths[1], args.overrides)), flush=True)


if __name__ == "__main__":
    main()
