"""The failsafe issue's table: `swarm-gcs sim SCENARIO` under faults, as a new user would cause
them, judged on the simulator's truth.

Each case launches `swarm-gcs sim SCENARIO --no-live --base-port P` as a child process and, at
a moment of the flight (station time), either freezes the station (SIGSTOP, then SIGCONT
`length` seconds later: its main process, or every process of it) or blacks out its MAVLink
link (nftables drops the UDP of the vehicles' ports on loopback: every vehicle, or one).
Prints one JSON line per case: truth min separation, violation samples, goals reached,
failsafes and resumptions (from summary.json), and the fault's moment in station time.

    .venv/bin/python benchmarks/bench_faults.py [--scenario config/scenarios/sphere24_swap.toml]
        [--cases none freeze-main:0.8@9 freeze-all:1.5@12 blackout:1@9 blackout-one:3@10]

A case is "none" or faults KIND:LENGTH@SECONDS joined by "+" (station time: seconds after the
log says it flies); KIND is freeze-main, freeze-all (every station process, not the simulated
vehicles), blackout or blackout-one (vehicle 0). Blackouts need root and
`nft`. Run it under the flight lock (`flock /tmp/swarm-flight.lock ...`): it flies in real
time.

--quick (what CI runs, seconds): seed_custom for 8 s, its main process frozen 0.5 s at 2 s.

Fields (one bullet per field, or per fields described together):
- case: the case as given.
- exit: the sim's exit code.
- caused: [kind, length [s], station time [s]] of each fault as caused.
- min_separation, violations: [m] the truth's smallest distance between two vehicles and its
  samples closer than min_separation (summary.json; null when the sim failed).
- reached, drones: vehicles at their goals at the end, and of the fleet.
- failsafes, resumed: vehicles that left offboard, and those put back (summary.json).
- longest_stall.{station,streamer}: [s] the longest pause of the station's loop and of the
  setpoint streamer's loop.
- sim_holds: failsafe HOLDs the simulated vehicles logged.
- deadline_misses, lost: replans that missed their deadline; vehicles declared lost.
- out: the case's output directory.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
NFT_TABLE = "failsafe_bench"
SIM_FLEET_NAME = "swarm-sim-fleet"
"""The simulated fleet's process name (sim.fleet_process): the vehicles, not the station."""
FLYING = "station: streaming -> flying"


def children_of(pid: int) -> list[int]:
    """Every descendant of `pid` (from /proc)."""
    found: list[int] = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid:
            child = int(entry.name)
            found += [child, *children_of(child)]
    return found


def nft(*args: str) -> None:
    subprocess.run(["nft", *args], check=True, capture_output=True, timeout=10)


def blackout(ports: range, on: bool) -> None:
    """Drop (on) or pass again (off) loopback UDP to and from `ports`."""
    if on:
        subprocess.run(["nft", "delete", "table", "inet", NFT_TABLE], capture_output=True)
        nft("add", "table", "inet", NFT_TABLE)
        nft("add", "chain", "inet", NFT_TABLE, "out",
            "{ type filter hook output priority 0 ; }")
        span = f"{ports.start}-{ports.stop - 1}"
        nft("add", "rule", "inet", NFT_TABLE, "out", "udp", "dport", span, "drop")
        nft("add", "rule", "inet", NFT_TABLE, "out", "udp", "sport", span, "drop")
    else:
        subprocess.run(["nft", "delete", "table", "inet", NFT_TABLE], capture_output=True)


def wait_flying(log: Path, proc: subprocess.Popen[bytes], timeout: float = 120.0) -> float | None:
    """The monotonic time at which the station's log says it flies (station time 0)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end and proc.poll() is None:
        if FLYING in log.read_text(errors="replace"):
            return time.monotonic()
        time.sleep(0.01)
    return None


@dataclass(frozen=True)
class Fault:
    """A fault at station time `at` [s] for `length` [s]: "freeze-main" (SIGSTOP of the
    station's main process), "freeze-all" (of every station process: main, setpoint streamer,
    planner; not the simulated vehicles), "blackout" (every vehicle's MAVLink UDP dropped) or
    "blackout-one" (vehicle 0's)."""

    kind: str
    length: float
    at: float

    @classmethod
    def parse(cls, text: str) -> Fault:
        kind, _, rest = text.partition(":")
        if kind not in KINDS:
            raise ValueError(f"fault {text!r}: expected KIND:LENGTH@SECONDS, KIND one of {KINDS}")
        length, at = (float(x) for x in rest.split("@"))
        return cls(kind, length, at)


KINDS = ("freeze-main", "freeze-all", "blackout", "blackout-one")


def station_processes(pid: int) -> list[int]:
    """The station's processes: `pid` and its descendants but the simulated fleet's."""
    found = [pid]
    for child in children_of(pid):
        try:
            comm = Path(f"/proc/{child}/comm").read_text().strip()
        except OSError:
            continue
        if comm != SIM_FLEET_NAME:
            found.append(child)
    return found


def apply(fault: Fault, proc: subprocess.Popen[bytes], base_port: int, size: int) -> None:
    """Cause `fault` now, for its length (blocking)."""
    if fault.kind.startswith("freeze"):
        pids = station_processes(proc.pid) if fault.kind == "freeze-all" else [proc.pid]
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(fault.length)
        finally:
            for pid in pids:
                os.kill(pid, signal.SIGCONT)
    else:
        ports = range(base_port, base_port + (1 if fault.kind == "blackout-one" else size))
        blackout(ports, True)
        try:
            time.sleep(fault.length)
        finally:
            blackout(ports, False)


def fly(scenario: Path, faults: list[Fault], base_port: int, out: Path,
        overrides: list[str] = ()) -> dict[str, Any]:  # type: ignore[assignment]
    """`swarm-gcs sim scenario` with `faults` caused at their station times; its summary
    (empty if it failed) and what was caused when."""
    size = sum(1 for line in scenario.read_text().splitlines() if line.strip() == "[[drones]]")
    log = out / "sim.log"
    cmd = [sys.executable, "-m", "gcs.cli", "-v", "sim", str(scenario), "--no-live", "--out",
           str(out), "--base-port", str(base_port)]
    for override in overrides:
        cmd += ["--set", override]
    with open(log, "wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
    caused: list[tuple[str, float, float]] = []
    try:
        flying = wait_flying(log, proc)
        for fault in sorted(faults, key=lambda f: f.at):
            if flying is None or proc.poll() is not None:
                break
            time.sleep(max(0.0, fault.at - (time.monotonic() - flying)))
            caused.append((fault.kind, fault.length, time.monotonic() - flying))
            apply(fault, proc, base_port, size)
        code = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        blackout(range(0), False)
    summary = json.loads((out / "summary.json").read_text()) if code == 0 else {}
    return {"exit": code, "caused": caused, "summary": summary, "log": log}


def run_case(scenario: Path, case: str, base_port: int, out: Path,
             overrides: list[str] = ()) -> dict[str, Any]:  # type: ignore[assignment]
    """One case ("none", or faults joined by "+") as a JSON-able line."""
    faults = [] if case == "none" else [Fault.parse(f) for f in case.split("+")]
    flown = fly(scenario, faults, base_port, out, overrides)
    summary = flown["summary"]
    text = flown["log"].read_text(errors="replace")
    return {
        "case": case,
        "exit": flown["exit"],
        "caused": flown["caused"],
        "min_separation": summary.get("min_separation"),
        "violations": summary.get("violations"),
        "reached": sum(summary.get("reached", [])),
        "drones": summary.get("drones"),
        "failsafes": len(summary.get("failsafes") or []),
        "resumed": len(summary.get("resumed") or []),
        "longest_stall": summary.get("longest_stall"),
        "sim_holds": len(re.findall(r"failsafe HOLD", text)),
        "deadline_misses": summary.get("deadline_misses"),
        "lost": len(summary.get("lost_vehicles", [])),
        "out": str(out),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path,
                        default=ROOT / "config" / "scenarios" / "sphere24_swap.toml")
    parser.add_argument("--cases", nargs="+", default=["none", "freeze-main:0.8@9"])
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="KEY=VALUE", help="scenario override, as swarm-gcs sim's")
    parser.add_argument("--base-port", type=int, default=24000)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--quick", action="store_true",
                        help="seed_custom for 8 s, one 0.5 s freeze of the main process")
    args = parser.parse_args(argv)
    if args.quick:
        args.scenario = ROOT / "config" / "scenarios" / "seed_custom.toml"
        args.cases, args.overrides = ["freeze-main:0.5@2"], [*args.overrides, "duration=8"]
    root = args.out or Path(tempfile.mkdtemp(prefix="bench-faults-"))
    for n, case in enumerate(args.cases):
        out = root / f"{n:02d}-{case.replace(':', '_').replace('@', '_at_')}"
        out.mkdir(parents=True, exist_ok=True)
        print(json.dumps(run_case(args.scenario, case, args.base_port, out, args.overrides)),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
