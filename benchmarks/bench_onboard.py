"""Onboard execution's cost per drone: each companion's CPU per round against its share of the
in-process planner, CPU per message, replan times and bytes per round, in one run.

Flies the scenario with `swarm-gcs sim --execution onboard` (the simulated fleet, a zenoh
router and one companion process per drone on this machine, in real time), each companion
counting its flight rounds' cost (`gcs.onboard.round_cost.RoundCost`), and the same
scenario on the ideal plant with every agent in one process. Prints one JSON object:

    python benchmarks/bench_onboard.py [--scenario FILE.toml] [--quick]

--quick (what CI runs): the scenario's first two drones for 4 s.

Fields (one bullet per field, or per fields described together):
- scenario, drones: the scenario's name and size.
- rounds: flight rounds per companion (the warm-up and the first flight round not counted).
- cpu_ms_per_round_per_drone.{planner,process}: [ms] a companion's CPU per round, its
  planning thread's and its whole process's (loop, zenoh's threads, setpoint stream), the
  mean over the companions.
- inprocess_cpu_ms_per_round_per_drone: [ms] a drone's share of a round of the in-process
  planner (its wall time in one thread over the drones), on the ideal plant.
- cpu_ratio: planner CPU per round onboard over that share (the issue's target: within 3).
- exchange_cpu_us: [us] CPU of one put and one receive of a Trajectory-sized message between
  two zenoh sessions (benchmarks/bench_zenoh.py's measurement; the target: under 40).
- replan_ms.{p50,p99}: [ms] the companions' flight rounds' wall times, from the round's start
  to its plan (the target: p99 under 200).
- puts_per_round_per_drone, bytes_per_round_per_drone: a companion's ADMM puts and their
  bytes per round, its reports included in the bytes.
- min_separation, violations, reached: the flight on the simulator's truth.
- within_targets.{cpu_ratio,exchange_cpu_us,replan_p99}: each target met.
- machine.{cpus,python}: CPUs and Python version.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import asyncio  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from gcs.simflight.onboard_flight import fly_onboard  # noqa: E402
from planner.mpc import fly_ideal  # noqa: E402
from planner.scenarios.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_zenoh import one_way_latency, percentiles  # noqa: E402

QUICK_DRONES, QUICK_S = 2, 4.0
TARGETS = {"cpu_ratio": 3.0, "exchange_cpu_us": 40.0, "replan_p99_ms": 200.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path,
                        default=ROOT / "config" / "scenarios" / "seed_custom.toml")
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    pings = 300
    if args.quick:
        scenario = replace(scenario, drones=scenario.drones[:QUICK_DRONES], duration=QUICK_S)
        pings = 30
    m = scenario.size

    fly_ideal(scenario)  # warm-up
    here = [fp.wall_time for fp in fly_ideal(scenario).fleet_plans]
    share = float(np.mean(here)) / m

    with tempfile.TemporaryDirectory() as out:
        summary = asyncio.run(fly_onboard(scenario, out))
        costs = [json.loads((Path(out) / f"companion{i}.json").read_text()) for i in range(m)]
    rounds = [max(c["rounds"], 1) for c in costs]
    planner = float(np.mean([c["planner_cpu"] / r for c, r in zip(costs, rounds)]))
    process = float(np.mean([c["process_cpu"] / r for c, r in zip(costs, rounds)]))
    puts = float(np.mean([c["puts"] / r for c, r in zip(costs, rounds)]))
    flight_s = scenario.duration
    # the reports' bytes are put in and out of the rounds: per round of replan_period
    per_round = scenario.planner.replan_period / max(flight_s, 1e-9)
    sent = float(np.mean([c["put_bytes"] / r + c["report_bytes"] * per_round
                          for c, r in zip(costs, rounds)]))
    _, exchange = one_way_latency(scenario.planner.horizon, m, pings)
    replan = percentiles([w for c in costs for w in c["walls"]])
    print(json.dumps({
        "scenario": scenario.name,
        "drones": m,
        "rounds": int(np.min(rounds)),
        "cpu_ms_per_round_per_drone": {"planner": round(planner * 1e3, 2),
                                       "process": round(process * 1e3, 2)},
        "inprocess_cpu_ms_per_round_per_drone": round(share * 1e3, 2),
        "cpu_ratio": round(planner / share, 2),
        "exchange_cpu_us": round(exchange * 1e6, 1),
        "replan_ms": replan,
        "puts_per_round_per_drone": round(puts, 1),
        "bytes_per_round_per_drone": round(sent),
        "min_separation": summary["min_separation"],
        "violations": summary["violations"],
        "reached": sum(summary["reached"]),
        "within_targets": {
            "cpu_ratio": planner / share <= TARGETS["cpu_ratio"],
            "exchange_cpu_us": exchange * 1e6 <= TARGETS["exchange_cpu_us"],
            "replan_p99": replan["p99"] <= TARGETS["replan_p99_ms"],
        },
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
    }))


if __name__ == "__main__":
    main()
