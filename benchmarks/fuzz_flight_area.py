"""The flight-area fuzz campaign (issue 28): random fleets in random worlds, flown on the ideal
plant and judged by tests/flight_area_cases.py (its own sampler at 1 kHz, no planner code).

    python benchmarks/fuzz_flight_area.py [--cases 300] [--first-seed 0] [--no-world]
        [--issue] [--out FILE.jsonl] [--quick]

Prints one JSON line per case and a last line of totals. `--no-world` leaves the [world] table
out of the scenarios, for a build that does not know it (the judge still holds the flight to
it); `--issue` flies the issue's two cases rebuilt (tests/flight_area_cases.py: issue_head_on,
issue_line_reversal) instead; `--quick` flies one small case (seed 37: 3 drones, 40 % loss,
a ceiling, a box fence, speed limits and 3 obstacles; about 3 s, where seed 0's 11 drones take
18 s).

Fields (of a case's line; a case that crashed has only `case` and `crash`):
- case: the case's label.
- params.{seed,size,layout,graph,capped,loss,close_start,waypoints,ceiling,fence,speed,
  obstacles}: what was drawn (tests/flight_area_cases.py `CaseParams`).
- area_failures: the limits the flown motion broke (empty: none).
- separation_excess: [m] the deepest a pair came inside min_separation (<= 0: none).
- lowest_z, floor: [m] the lowest flown sample and the floor.
- worst_off_path, worst_drone_off_path: [m] the largest distance off a path, and whose.
- straight_s, last_arrival_s: [s] the straight-line time and the last drone's arrival.
- within_2x, within_3x: the last arrival within twice / three times the straight-line time.
- goal_error_end: [m] each drone's distance from its goal at the end.
- fallbacks, uncertified: plans that fell back, plans not certified.
- wall_s: [s] the case's wall time.
- crash: the exception, or null.

Totals (the last line, under `total`):
- cases, crashes: cases flown and crashed.
- area_failures, separation_failures, off_path_over_2m: cases with any.
- within_2x, within_3x: cases whose last arrival is within the budget.
- wall_s: [s] the flown cases' wall time.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from flight_area_cases import (  # noqa: E402
    Case,
    draw_params,
    issue_head_on,
    issue_line_reversal,
    judge,
    make_case,
)

from planner.mpc import fly_ideal  # noqa: E402
from planner.scenarios.scenario import parse_scenario  # noqa: E402


def run_case(case: Case, with_world: bool) -> dict[str, Any]:
    doc = dict(case.doc)
    if not with_world or not case.world:
        doc.pop("world", None)
    tick = time.perf_counter()
    scenario = parse_scenario(doc, source=case.doc["name"])
    flight = fly_ideal(scenario)
    wall = time.perf_counter() - tick
    v = judge(case, flight.t, flight.positions, flight.velocities, flight.accelerations)
    plans = [p for fp in flight.fleet_plans for p in fp.plans if p is not None]
    out: dict[str, Any] = {
        "case": case.label,
        "params": dataclasses.asdict(case.params),
        "area_failures": v.area_failures(),
        "separation_excess": v.separation_excess,
        "lowest_z": v.lowest_z,
        "floor": case.world["floor"],
        "worst_off_path": v.worst_off_path,
        "worst_drone_off_path": int(np.argmax(v.off_path)),
        "straight_s": case.straight,
        "last_arrival_s": v.last_arrival,
        "within_2x": v.last_arrival <= case.budget(2.0),
        "within_3x": v.last_arrival <= case.budget(3.0),
        "goal_error_end": [float(e) for e in
                           np.linalg.norm(flight.positions[-1] - scenario.goals(), axis=1)],
        "fallbacks": sum(p.fallback for p in plans),
        "uncertified": sum(not p.certified for p in plans),
        "wall_s": wall,
        "crash": None,
    }
    return out


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


QUICK_SEED = 37
"""The case --quick flies: small, and with every kind of limit the world has."""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", type=int, default=300)
    parser.add_argument("--first-seed", type=int, default=0)
    parser.add_argument("--no-world", action="store_true")
    parser.add_argument("--issue", action="store_true")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--quick", action="store_true", help=f"one case (seed {QUICK_SEED})")
    args = parser.parse_args(argv)
    if args.quick:
        args.cases, args.first_seed = 1, QUICK_SEED
    logging.disable(logging.WARNING)
    if args.issue:
        cases = [issue_head_on(), issue_line_reversal()]
    else:
        cases = []
        for seed in range(args.first_seed, args.first_seed + args.cases):
            cases.append(make_case(draw_params(np.random.default_rng(seed), seed)))
    sink = args.out.open("w", encoding="utf-8") if args.out else None
    rows = []
    for case in cases:
        try:
            row = run_case(case, not args.no_world)
        except Exception as e:  # a crash is a finding too
            row = {"case": case.label, "crash": f"{type(e).__name__}: {e}"}
        rows.append(row)
        line = json.dumps(_clean(row))
        print(line, flush=True)
        if sink:
            sink.write(line + "\n")
            sink.flush()
    flown = [r for r in rows if r["crash"] is None]
    total = {
        "cases": len(rows),
        "crashes": len(rows) - len(flown),
        "area_failures": sum(bool(r["area_failures"]) for r in flown),
        "separation_failures": sum(r["separation_excess"] > 1e-6 for r in flown),
        "off_path_over_2m": sum(r["worst_off_path"] > 2.0 for r in flown),
        "within_2x": sum(r["within_2x"] for r in flown),
        "within_3x": sum(r["within_3x"] for r in flown),
        "wall_s": sum(r["wall_s"] for r in flown),
    }
    print(json.dumps({"total": total}), flush=True)
    if sink:
        sink.write(json.dumps({"total": total}) + "\n")
        sink.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
