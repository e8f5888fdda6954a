"""Planner scaling: replan time, iterations, safety and goals against fleet size, per layout.

Flies generated scenarios (planner/scenarios/generator.py: above 25 drones, each capped to its 24
nearest neighbours unless --max-neighbours says otherwise, 0 for the complete graph) on the
ideal plant (planner.mpc.fly_ideal: in-process transport, one thread, BLAS pinned to one
core) and prints one JSON line per kind and size, then draws `scale.png`: time per replan
against drones, log-log, p50 and p99 per kind, with the 1 s real-time line (the replan period
of the generated scenarios).

    python benchmarks/bench_scale.py [--kinds sphere-swap random ...] [--sizes 5 10 25 ...]
                                     [--rounds R] [--seed S] [--max-neighbours K]
                                     [--plot scale.png] [--quick]

--quick (what CI runs, seconds): every kind with 3 drones, 2 replans each.

Each case runs in a forked child process, so that its peak memory is its own.

Fields (one bullet per field, or per fields described together):
- benchmark: "planner_scale".
- kind, drones, seed, scenario: the generated layout, its size, seed and name.
- max_neighbours: the graph's cap (0 for none).
- flight_s: [s] simulated time flown.
- rounds: replans.
- truncated: true when --rounds cut the flight short.
- replan_ms.{p50,p99,max}: [ms] wall time of one fleet replan, all agents in lock step.
- iterations.{mean,max}: ADMM iterations per replan.
- max_iterations: the cap.
- violations: pair-samples of the flown motion closer than min_separation (gcs.results).
- min_separation_m: [m] the smallest distance flown.
- goals_reached: drones within the scenario's goal_tolerance at the end.
- fallbacks, uncertified: drone-rounds.
- flight_wall_s: [s] wall time of the flight.
- peak_rss_mb: [MB] the child's maximum resident set (with the roughly 100 MB of imports it
  shares with the parent).
- python: its version.
A case that fails prints benchmark, kind, drones and error instead.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from multiprocessing.connection import Connection  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any, TextIO  # noqa: E402

import matplotlib  # noqa: E402
import matplotlib.ticker  # noqa: E402

matplotlib.use("Agg")

from matplotlib.figure import Figure  # noqa: E402

from gcs.results.summary import make_summary  # noqa: E402
from planner.mpc import fly_ideal  # noqa: E402
from planner.scenarios.generator import KINDS, generate, scenario_document  # noqa: E402
from planner.scenarios.scenario import Scenario, parse_scenario  # noqa: E402

SIZES = (5, 10, 25, 50, 100, 200)
REAL_TIME_S = 1.0
"""[s] The generated scenarios' replan period: a replan slower than this misses real time."""


def scenario_for(
    kind: str, drones: int, seed: int, rounds: int | None, max_neighbours: int | None = None
) -> Scenario:
    """The generated scenario, cut to `rounds` replans if given, its graph capped to
    `max_neighbours` per drone (None: the generator's cap; 0: the complete graph)."""
    scenario = parse_scenario(scenario_document(generate(kind, drones, seed), max_neighbours))
    if rounds is not None:
        period = scenario.planner.replan_period
        scenario = dataclasses.replace(scenario, duration=min(scenario.duration, rounds * period))
    return scenario


def run_case(
    kind: str, drones: int, seed: int = 0, rounds: int | None = None,
    max_neighbours: int | None = None,
) -> dict[str, Any]:
    """Fly one generated scenario and measure it (memory is measured by `run_isolated`)."""
    scenario = scenario_for(kind, drones, seed, rounds, max_neighbours)
    tick = time.perf_counter()
    flight = fly_ideal(scenario)
    wall = time.perf_counter() - tick
    plans = flight.fleet_plans
    summary = make_summary(
        scenario,
        flight.t,
        flight.positions,
        [fp.wall_time for fp in plans],
        [fp.iterations for fp in plans],
        sum(len(fp.fallbacks) for fp in plans),
        len(plans),
        uncertified=sum(len(fp.uncertified) for fp in plans),
    )
    ms = {k: None if v is None else round(1e3 * v, 1) for k, v in summary.plan_time_s.items()}
    return {
        "benchmark": "planner_scale",
        "kind": kind,
        "drones": drones,
        "seed": seed,
        "max_neighbours": scenario.graph.max_neighbours,
        "scenario": scenario.name,
        "flight_s": scenario.duration,
        "rounds": len(plans),
        "truncated": scenario.duration < generate(kind, drones, seed).duration,
        "replan_ms": ms,
        "iterations": {k: None if v is None else round(v, 1)
                       for k, v in summary.admm_iterations.items()},
        "max_iterations": scenario.planner.max_iterations,
        "violations": summary.violations,
        "min_separation_m": None if summary.min_separation is None
        else round(summary.min_separation, 4),
        "goals_reached": sum(summary.reached),
        "fallbacks": summary.fallbacks,
        "uncertified": summary.uncertified,
        "flight_wall_s": round(wall, 2),
    }


def _child(conn: Connection, kind: str, drones: int, seed: int, rounds: int | None,
           max_neighbours: int | None) -> None:
    try:
        result = run_case(kind, drones, seed, rounds, max_neighbours)
        # ru_maxrss is in KiB on Linux.
        result["peak_rss_mb"] = round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)
        conn.send(result)
    except Exception as e:  # reported as the case's result, so the other cases still run
        conn.send({"benchmark": "planner_scale", "kind": kind, "drones": drones,
                   "error": f"{type(e).__name__}: {e}"})
    finally:
        conn.close()


def run_isolated(
    kind: str, drones: int, seed: int, rounds: int | None, max_neighbours: int | None = None
) -> dict[str, Any]:
    """`run_case` in a forked child, with the child's peak memory."""
    context = multiprocessing.get_context("fork")
    receive, send = context.Pipe(duplex=False)
    process = context.Process(target=_child,
                              args=(send, kind, drones, seed, rounds, max_neighbours))
    process.start()
    send.close()
    try:
        result: dict[str, Any] = receive.recv()
    except EOFError:
        result = {"benchmark": "planner_scale", "kind": kind, "drones": drones,
                  "error": "the child process died"}
    process.join()
    return result


def scale_figure(results: Sequence[dict[str, Any]]) -> Figure:
    """Replan time p50 (solid) and p99 (dashed) [s] against drones, per kind, log-log."""
    fig = Figure(figsize=(7, 5))
    ax = fig.add_subplot()
    colours = matplotlib.colormaps["tab10"]
    for n, kind in enumerate(dict.fromkeys(r["kind"] for r in results)):
        rows = sorted((r for r in results if r["kind"] == kind and "replan_ms" in r),
                      key=lambda r: r["drones"])
        if not rows:
            continue
        m = [r["drones"] for r in rows]
        colour = colours(n % colours.N)
        ax.plot(m, [r["replan_ms"]["p50"] / 1e3 for r in rows], "o-", color=colour,
                label=f"{kind} p50")
        ax.plot(m, [r["replan_ms"]["p99"] / 1e3 for r in rows], "s--", color=colour,
                alpha=0.6, label=f"{kind} p99")
    ax.axhline(REAL_TIME_S, color="black", lw=1.2, label="real time (replan period 1 s)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    sizes = sorted({r["drones"] for r in results})
    ax.set_xticks(sizes, [str(m) for m in sizes])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.set_xlabel("drones")
    ax.set_ylabel("time per replan [s] (whole fleet, one thread)")
    ax.set_title("Distributed ADMM planner on the ideal plant")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def main(argv: Sequence[str] | None = None, out: TextIO | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    parser.add_argument("--sizes", nargs="+", type=int, default=list(SIZES))
    parser.add_argument("--rounds", type=int, default=None, help="replans per flight at most")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random layouts")
    parser.add_argument("--max-neighbours", type=int, default=None,
                        help="cap each drone's graph to its K nearest (0: the complete graph; "
                        "default: the generator's, 24 above 25 drones)")
    parser.add_argument("--plot", type=Path, default=Path("scale.png"), help="figure to write")
    parser.add_argument("--quick", action="store_true",
                        help="every kind with 3 drones, 2 replans each (a smoke run)")
    args = parser.parse_args(argv)
    if args.quick:
        args.kinds, args.sizes, args.rounds = list(KINDS), [3], 2
    out = out or sys.stdout
    # Warm-up in the parent, inherited by every child: imports and the first QP matrices.
    run_case("random", 2, rounds=1)
    results = []
    for kind in args.kinds:
        for m in args.sizes:
            result = run_isolated(kind, m, args.seed, args.rounds, args.max_neighbours)
            result["python"] = platform.python_version()
            results.append(result)
            print(json.dumps(result), file=out, flush=True)
    scale_figure(results).savefig(args.plot, dpi=120, bbox_inches="tight")


if __name__ == "__main__":
    main()
