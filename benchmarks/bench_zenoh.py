"""Planner agents over zenoh against in-process: replan time, message latency, bytes per round.

Flies `seed_custom` on the ideal plant twice: all agents in this process (`FleetPlanner`), then
one `swarm-gcs agent` process per drone over zenoh on loopback (the station's session is the
router). Prints one JSON object:

    python benchmarks/bench_zenoh.py [--repeat R] [--scenario FILE.toml] [--quick]

--quick (what CI runs, seconds): the scenario's first two drones, one repetition of its first
3 s (3 rounds: with 2, the agents took the next flight's round 0 for a late round of the last
one and did not answer), 30 pings.

Fields (one bullet per field, or per fields described together):
- scenario, drones: the scenario's name and size.
- rounds: rounds timed over zenoh.
- replan_ms_inprocess.{p50,p99}, replan_ms_zenoh.{p50,p99}: [ms] the station's replan wall
  time, all agents in this process / one agent process per drone over zenoh.
- iterations_mean: ADMM iterations per round (the same in both).
- one_way_latency_ms: [ms] median one-way time of a Trajectory-sized message (the
  scenario's horizon, one convergence mask) between two zenoh sessions over loopback TCP
  (ping-pong between this process and a child process, halved).
- bytes_per_round_per_drone, messages_per_round_per_drone: ADMM message bytes (payloads, all
  kinds) and puts per round and drone, counted by a subscriber on the router in one more
  flight (not timed: it is one more receiver of every message).
- deliveries_per_round_per_drone: messages received per round and drone (a put reaches each
  receiver its key names).
- request_bytes_per_round: the station's request.
- plan_bytes_per_drone: one plan's reply.
- cpu_ms_per_round_inprocess: [ms] CPU of a round, all agents in this process (its planner's
  wall time, one busy thread).
- agents_cpu_ms_per_round.{planner,callbacks,zenoh,total}: [ms] the agent processes' CPU per
  round (user + system, from /proc) over the timed flights, by part (`thread_cpu`) and in all.
- exchange_cpu_us: [us] CPU of this process per ping-pong of the latency measurement (one
  put and one receive of a Trajectory): what a message costs to handle, whatever the planner.
- target_ms: [ms] the issue's target, 2 x in-process p50 + iterations x 2 x latency.
- within_target: p50 over zenoh within target_ms.
- machine.{cpus,python}: CPUs and Python version.
"""

from __future__ import annotations

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import platform  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from gcs.planning.agent_processes import loopback_fleet  # noqa: E402
from gcs.ports import HOST, free_tcp_port  # noqa: E402
from planner.mpc import fly_ideal  # noqa: E402
from planner.protocol import wire, wire_messages  # noqa: E402
from planner.protocol.messages import Trajectory  # noqa: E402
from planner.protocol.zenoh_transport import fleet_key, open_session  # noqa: E402
from planner.scenarios.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PINGS = 300
QUICK_S = 3.0
"""[s] Of the flights --quick flies."""
PARTS = ("planner", "callbacks", "zenoh")
"""The parts of an agent process's CPU (`thread_cpu`)."""


def percentiles(values: list[float]) -> dict[str, float]:
    a = np.asarray(values) * 1e3
    return {"p50": round(float(np.percentile(a, 50)), 2),
            "p99": round(float(np.percentile(a, 99)), 2)}


def thread_cpu(pid: int) -> dict[int, tuple[str, float]]:
    """Thread id -> (part, [s] CPU so far, user + system) of process `pid` (Linux /proc).
    The part: "planner" (the main thread, which runs the agents), "callbacks" (zenoh-python's
    threads that run the subscribers' Python callbacks, named "python") or "zenoh" (zenoh's
    own runtime threads: rx, tx, net, ...)."""
    out = {}
    tick = os.sysconf("SC_CLK_TCK")
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            name = (task / "comm").read_text().strip()
            fields = (task / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:  # the thread has ended
            continue
        tid = int(task.name)
        part = "planner" if tid == pid else "callbacks" if name == "python" else "zenoh"
        out[tid] = (part, (int(fields[11]) + int(fields[12])) / tick)
    return out


def cpu_by_part(before: dict[int, tuple[str, float]],
                after: dict[int, tuple[str, float]]) -> dict[str, float]:
    """[s] CPU spent between two `thread_cpu` readings, by part."""
    parts = dict.fromkeys(PARTS, 0.0)
    for tid, (part, cpu) in after.items():
        parts[part] += cpu - before.get(tid, (part, 0.0))[1]
    return parts


def _echo(endpoint: str, ready: Any) -> None:
    session = open_session(None, {"connect/endpoints": [endpoint]})
    pub = session.declare_publisher("bench/pong", express=True)
    sub = session.declare_subscriber("bench/ping", lambda s: pub.put(s.payload.to_bytes()))
    ready.set()
    time.sleep(60)  # the parent terminates it
    sub.undeclare()
    session.close()


def one_way_latency(horizon: int, drones: int, pings: int = PINGS) -> tuple[float, float]:
    """[s] Median one-way time of a Trajectory of `horizon` steps over loopback TCP (with one
    convergence mask: every one of `drones` converged, as a complete graph's last
    iteration), and [s] this process's CPU per ping-pong (a put and a receive), of `pings`."""
    endpoint = f"tcp/{HOST}:{free_tcp_port()}"
    session = open_session(None, {"mode": "router", "listen/endpoints": [endpoint]})
    ctx = mp.get_context("spawn")
    ready = ctx.Event()
    child = ctx.Process(target=_echo, args=(endpoint, ready), daemon=True)
    child.start()
    try:
        ready.wait(60)
        everyone = (1 << drones) - 1
        payload = wire_messages.encode(
            Trajectory(0, 0, 1, np.zeros((horizon, 3)), ((0, everyone),)), "b")
        back = threading.Event()
        sub = session.declare_subscriber("bench/pong", lambda s: back.set())
        pub = session.declare_publisher("bench/ping", express=True)
        time.sleep(0.5)  # the child's subscriber is routed
        rtts = []
        cpu = time.process_time()
        for _ in range(pings):
            back.clear()
            t = time.perf_counter()
            pub.put(payload)
            if back.wait(1.0):
                rtts.append(time.perf_counter() - t)
        cpu = (time.process_time() - cpu) / pings
        sub.undeclare()
        pub.undeclare()
    finally:
        child.terminate()
        child.join(5)
        session.close()
    return float(np.median(rtts)) / 2, cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--scenario", type=Path,
                        default=ROOT / "config" / "scenarios" / "seed_custom.toml")
    parser.add_argument("--quick", action="store_true",
                        help=f"two drones, one repetition of the first {QUICK_S:g} s, 30 pings "
                        "(a smoke run)")
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    pings = PINGS
    if args.quick:
        scenario = dataclasses.replace(scenario, drones=scenario.drones[:2],
                                       duration=min(scenario.duration, QUICK_S))
        args.repeat, pings = 1, 30
    m = scenario.size

    fly_ideal(scenario)  # warm-up
    here: list[float] = []
    iterations: list[int] = []
    for _ in range(args.repeat):
        flight = fly_ideal(scenario)
        here += [fp.wall_time for fp in flight.fleet_plans]
        iterations += [fp.iterations for fp in flight.fleet_plans]

    fleet, processes = loopback_fleet(scenario.planner, "bench", m, budget=30.0)
    counted = {"bytes": 0, "messages": 0, "deliveries": 0}
    lock = threading.Lock()

    def count(sample: Any) -> None:
        with lock:
            counted["bytes"] += len(sample.payload.to_bytes())
            counted["messages"] += 1
            counted["deliveries"] += len(str(sample.key_expr).split("/to/", 1)[1].split("/"))

    over: list[float] = []
    rounds = tapped = request_bytes = plan_bytes = 0
    try:
        processes.start()
        fleet.wait_for_agents(timeout=120.0)
        fly_ideal(scenario, planner=fleet)  # warm-up of the agents
        fleet.request_bytes = 0
        pids = [p.pid for p in processes.processes.values()]
        cpu_before = [thread_cpu(pid) for pid in pids]
        for _ in range(args.repeat):
            flight = fly_ideal(scenario, planner=fleet)
            over += [fp.wall_time for fp in flight.fleet_plans]
            rounds += len(flight.fleet_plans)
            plan_bytes = len(wire.encode_plan(wire.PlanReport(flight.fleet_plans[0].plans[0]),
                                              "bench"))
        agents_cpu = dict.fromkeys(PARTS, 0.0)
        for pid, before in zip(pids, cpu_before):
            for part, cpu in cpu_by_part(before, thread_cpu(pid)).items():
                agents_cpu[part] += cpu
        request_bytes = fleet.request_bytes
        # The messages are counted in a flight of their own: the counting subscriber is one
        # more receiver of every message (and Python work on the shared cores), not timed.
        tap = fleet.session.declare_subscriber(fleet_key("bench", "admm", "**"), count)
        time.sleep(0.5)  # the agents' sessions know of the tap
        try:
            tapped = len(fly_ideal(scenario, planner=fleet).fleet_plans)
            time.sleep(0.2)
        finally:
            tap.undeclare()
    finally:
        processes.stop()
        fleet.close_blocking()
    latency, exchange_cpu = one_way_latency(scenario.planner.horizon, m, pings)
    p50_here = float(np.median(here))
    mean_it = float(np.mean(iterations))
    target = 2 * p50_here + mean_it * 2 * latency
    print(json.dumps({
        "scenario": scenario.name,
        "drones": m,
        "rounds": rounds,
        "replan_ms_inprocess": percentiles(here),
        "replan_ms_zenoh": percentiles(over),
        "iterations_mean": round(mean_it, 1),
        "one_way_latency_ms": round(latency * 1e3, 3),
        "bytes_per_round_per_drone": round(counted["bytes"] / max(tapped, 1) / m),
        "messages_per_round_per_drone": round(counted["messages"] / max(tapped, 1) / m, 1),
        "deliveries_per_round_per_drone": round(counted["deliveries"] / max(tapped, 1) / m, 1),
        "request_bytes_per_round": round(request_bytes / max(rounds, 1)),
        "plan_bytes_per_drone": plan_bytes,
        "cpu_ms_per_round_inprocess": round(float(np.mean(here)) * 1e3, 2),
        "agents_cpu_ms_per_round": {
            **{k: round(v / max(rounds, 1) * 1e3, 1) for k, v in agents_cpu.items()},
            "total": round(sum(agents_cpu.values()) / max(rounds, 1) * 1e3, 1),
        },
        "exchange_cpu_us": round(exchange_cpu * 1e6, 1),
        "target_ms": round(target * 1e3, 2),
        "within_target": bool(float(np.median(over)) <= target),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
    }))


if __name__ == "__main__":
    main()
