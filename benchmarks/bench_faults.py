"""The failsafe issue's table: `swarm-gcs sim SCENARIO` under faults, as a new user would cause
them, judged on the simulator's truth.

Each case launches `swarm-gcs sim SCENARIO --no-live --base-port P` as a child process and, at
a moment of the flight (station time), either freezes the station (SIGSTOP, then SIGCONT `length` seconds later:
its main process, or every process of it) or blacks out its MAVLink link (nftables drops the
UDP of the vehicles' ports on loopback: every vehicle, or one). Prints one JSON line per case:
truth min separation, violation samples, goals reached, failsafes and resumptions (from
summary.json), and the fault's moment in station time (from the log).

    .venv/bin/python benchmarks/bench_faults.py [--scenario config/scenarios/sphere24_swap.toml]
        [--cases none freeze-main:0.8@9 freeze-all:1.5@12 blackout:1@9 blackout-one:3@10]

A case is KIND:LENGTH@SECONDS (station time: seconds after the log says it flies); KIND is none, freeze-main, freeze-all,
blackout or blackout-one (vehicle 0). Blackouts need root and `nft`. Run it under the flight
lock (`flock /tmp/swarm-flight.lock ...`): it flies in real time.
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
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
NFT_TABLE = "failsafe_bench"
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


def run_case(scenario: Path, case: str, base_port: int, out: Path) -> dict[str, Any]:
    kind, _, rest = case.partition(":")
    length, at = (float(x) for x in rest.split("@")) if rest else (0.0, 0.0)
    size = sum(1 for line in scenario.read_text().splitlines() if line.strip() == "[[drones]]")
    log = out / "sim.log"
    cmd = [sys.executable, "-m", "gcs.cli", "-v", "sim", str(scenario), "--no-live", "--out",
           str(out), "--base-port", str(base_port)]
    with open(log, "wb") as err:
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, cwd=ROOT,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
    flying = wait_flying(log, proc)
    fault_at = None
    try:
        if kind != "none" and flying is not None:
            time.sleep(max(0.0, at - (time.monotonic() - flying)))
            fault_at = time.monotonic() - flying
            if kind.startswith("freeze"):
                pids = [proc.pid] + (children_of(proc.pid) if kind == "freeze-all" else [])
                for pid in pids:
                    os.kill(pid, signal.SIGSTOP)
                time.sleep(length)
                for pid in pids:
                    os.kill(pid, signal.SIGCONT)
            else:
                ports = range(base_port, base_port + (1 if kind == "blackout-one" else size))
                blackout(ports, True)
                try:
                    time.sleep(length)
                finally:
                    blackout(ports, False)
        code = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        blackout(range(0), False)
    summary = json.loads((out / "summary.json").read_text()) if code == 0 else {}
    text = log.read_text(errors="replace")
    holds = len(re.findall(r"failsafe HOLD", text))
    return {
        "case": case,
        "exit": code,
        "fault_at": fault_at,
        "min_separation": summary.get("min_separation"),
        "violations": summary.get("violations"),
        "reached": sum(summary.get("reached", [])),
        "drones": summary.get("drones"),
        "failsafes": summary.get("failsafes"),
        "resumed": summary.get("resumed"),
        "longest_stall": summary.get("longest_stall"),
        "sim_holds": holds,
        "deadline_misses": summary.get("deadline_misses"),
        "lost": len(summary.get("lost_vehicles", [])),
        "out": str(out),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path,
                        default=ROOT / "config" / "scenarios" / "sphere24_swap.toml")
    parser.add_argument("--cases", nargs="+", default=["none", "freeze-main:0.8@9"])
    parser.add_argument("--base-port", type=int, default=24000)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    root = args.out or Path(tempfile.mkdtemp(prefix="bench-faults-"))
    for n, case in enumerate(args.cases):
        out = root / f"{n:02d}-{case.replace(':', '_').replace('@', '_at_')}"
        out.mkdir(parents=True, exist_ok=True)
        print(json.dumps(run_case(args.scenario, case, args.base_port, out)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
