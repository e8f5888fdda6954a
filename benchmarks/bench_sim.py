"""Real-time factor of the simulator for fleets of 1, 10 and 50 vehicles.

Prints one JSON line per fleet size:

    .venv/bin/python benchmarks/bench_sim.py [--sizes 1 10 50] [--seconds 4] [--realtime-seconds 3]
                                             [--quick]

--quick (what CI runs, seconds): 1 and 10 vehicles, 0.5 s of each part.

Fields (one bullet per field, or per fields described together):
- benchmark: "sim".
- vehicles: the fleet's size.
- physics_rate_hz: [Hz] the fixed physics rate.
- sim_seconds, wall_seconds: [s] simulated and wall time of the physics stepped as fast as
  possible (each vehicle's flight-mode logic and position controller too), no network.
- real_time_factor: sim_seconds / wall_seconds.
- vehicle_steps_per_s: vehicle steps per wall second.
- realtime_cpu_load: CPU seconds / wall seconds of the real-time fleet (sockets open, full
  telemetry sent on loopback to nobody) over --realtime-seconds (this and the next two
  only when it is > 0).
- realtime_tx_packets_per_s: MAVLink packets the real-time fleet sent per second.
- realtime_skipped_seconds: [s] simulated time the real-time fleet skipped, being late.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim.fleet import SimFleet, Spawn  # noqa: E402
from sim.spawns import grid_spawns  # noqa: E402


def physics_rtf(count: int, seconds: float) -> dict[str, float]:
    spawns = grid_spawns(count)
    fleet = SimFleet(spawns)
    # Half the vehicles displaced from their hold point, so the controllers work.
    for v in fleet.vehicles[::2]:
        v.physics.x += 0.5
        v.physics.vy = 1.0
    start = time.perf_counter()
    steps = fleet.advance_to(seconds)
    wall = time.perf_counter() - start
    return {
        "sim_seconds": round(fleet.sim_time, 3),
        "wall_seconds": round(wall, 4),
        "real_time_factor": round(fleet.sim_time / wall, 2),
        "vehicle_steps_per_s": round(steps * count / wall),
    }


async def realtime_load(count: int, seconds: float, base_port: int) -> dict[str, float]:
    spawns = [Spawn(s.position_ned) for s in grid_spawns(count)]
    async with SimFleet(spawns, base_port=base_port) as fleet:
        await asyncio.sleep(0.3)
        tx0 = sum(v.link.tx_packets for v in fleet.vehicles)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        await asyncio.sleep(seconds)
        cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
        tx = sum(v.link.tx_packets for v in fleet.vehicles) - tx0
        lag = fleet.skipped_time
    return {
        "realtime_cpu_load": round(cpu / wall, 3),
        "realtime_tx_packets_per_s": round(tx / wall),
        "realtime_skipped_seconds": round(lag, 3),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 50])
    parser.add_argument("--seconds", type=float, default=4.0, help="simulated seconds")
    parser.add_argument("--realtime-seconds", type=float, default=3.0)
    parser.add_argument("--base-port", type=int, default=47000)
    parser.add_argument("--quick", action="store_true",
                        help="1 and 10 vehicles, 0.5 s of each part (a smoke run)")
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.seconds, args.realtime_seconds = [1, 10], 0.5, 0.5
    for count in args.sizes:
        result: dict[str, object] = {"benchmark": "sim", "vehicles": count,
                                     "physics_rate_hz": 250.0}
        result.update(physics_rtf(count, args.seconds))
        if args.realtime_seconds > 0 and math.isfinite(args.realtime_seconds):
            result.update(asyncio.run(realtime_load(count, args.realtime_seconds,
                                                    args.base_port)))
        print(json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
