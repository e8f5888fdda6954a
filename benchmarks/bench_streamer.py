"""What the setpoint streamer's own process costs: a scenario flown in the simulator with the
streamer in a process of its own (the default) and in the station's event loop, one JSON line
each: the setpoint rate (the lowest over the vehicles), the latency from a telemetry sample's
arrival to the setpoint computed from it (p50, p99, max), the CPU of the station's process,
of the streamer's and of the simulator's (fractions of one core over the flight), replans,
deadline misses and the truth's min separation.

    .venv/bin/python benchmarks/bench_streamer.py [--scenario config/scenarios/sphere24_swap.toml]
        [--runs 1] [--streamers process inprocess] [--quick]

--quick (what CI runs, seconds): seed_custom for 4 s, the streamer in its own process.

Real time: run it under the flight lock (`flock /tmp/swarm-flight.lock ...`).

Fields (one bullet per field, or per fields described together):
- scenario: the scenario's name.
- streamer: where the setpoint streams ran: "process" or "inprocess" ([station] streamer).
- setpoint_rate_hz: [Hz] the lowest setpoint rate over the vehicles flown.
- latency_ms.{p50,p99,max}: [ms] from a telemetry sample's arrival to the setpoint computed
  from it (null without samples).
- station_cpu, streamer_cpu, sim_cpu: CPU seconds of the station's process, of the streamer's
  (0 in process) and of the simulator's, over the flight's wall seconds.
- replans, deadline_misses: the station's replans and those that missed their deadline.
- min_separation: [m] the truth's smallest distance between two vehicles.
- reached: vehicles within goal_tolerance of their goals at the end.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gcs.config.station import StationConfig  # noqa: E402
from gcs.simflight.flight import fly_scenario  # noqa: E402
from planner.scenarios.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def run(scenario_path: Path, streamer: str, out: Path, duration: float | None = None
        ) -> dict[str, Any]:
    scenario = load_scenario(scenario_path)
    if duration is not None:
        scenario = replace(scenario, duration=duration)
    config = replace(StationConfig(), streamer=streamer)
    summary = asyncio.run(fly_scenario(scenario, out, station_config=config))
    cpu = summary["cpu"]
    latency = summary["setpoint_latency_s"]
    return {
        "scenario": summary["scenario"],
        "streamer": streamer,
        "setpoint_rate_hz": summary["setpoint_rate_hz"],
        "latency_ms": {k: None if v is None else round(v * 1e3, 2) for k, v in latency.items()},
        "station_cpu": round(cpu["process_fraction_of_one_core"], 3),
        "streamer_cpu": round(cpu["streamer_process_fraction_of_one_core"], 3),
        "sim_cpu": round(cpu["sim_process_fraction_of_one_core"], 3),
        "replans": summary["replans"],
        "deadline_misses": summary["deadline_misses"],
        "min_separation": round(summary["min_separation"], 3),
        "reached": sum(summary["reached"]),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path,
                        default=ROOT / "config" / "scenarios" / "sphere24_swap.toml")
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--streamers", nargs="+", default=["process", "inprocess"])
    parser.add_argument("--quick", action="store_true",
                        help="seed_custom for 4 s, the streamer process only (seconds)")
    args = parser.parse_args(argv)
    duration = None
    if args.quick:
        args.scenario = ROOT / "config" / "scenarios" / "seed_custom.toml"
        args.runs, args.streamers, duration = 1, ["process"], 4.0
    root = Path(tempfile.mkdtemp(prefix="bench-streamer-"))
    for k in range(args.runs):
        for streamer in args.streamers:
            row = run(args.scenario, streamer, root / f"{streamer}-{k}", duration)
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
