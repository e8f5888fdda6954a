"""What the operator console costs a flight: `swarm-gcs sim SCENARIO` without it, then with
`--console` and the page open in headless Chromium (Debian's, through playwright), `--runs`
times each way, alternating. Run it under the flight lock:

    flock /tmp/swarm-flight.lock .venv/bin/python benchmarks/bench_console.py [--runs 3]
        [--scenario config/scenarios/sphere24_swap.toml]

`--quick` flies seed_custom for 4 s once each way (the fields, not the figures).

Fields (one JSON line per flight; the console's own fields are null without it):
- scenario: the scenario's name.
- console: whether the console ran with a page open.
- setpoint_rate_hz, deadline_misses, min_separation, violations: the summary's ([Hz], count,
  [m], count).
- plan_time_p50_s: [s] the summary's median replan time.
- station_cpu_fraction: the station process's CPU, of one core.
- snapshot_build_ms.{p50,max}: [ms] what building a snapshot cost the station's loop, as the
  snapshots say.
- state_bytes: the size of one /api/state answer.
- browser_cpu_fraction: what the page's chromium took, of one core, on the same machine.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip


def chromium_cpu() -> float:
    """CPU seconds used so far by the live chromium processes (the page's browser)."""
    total = 0.0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)
            if fields[0].endswith("(chromium"):
                values = fields[1].split()
                total += (int(values[11]) + int(values[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError):
            continue
    return total


def fly(scenario: Path, out: Path, console: bool, extra: list[str]) -> dict[str, Any]:
    command = [str(Path(sys.executable).with_name("swarm-gcs")), "sim", str(scenario),
               "--no-live", "--out", str(out), *extra]  # fmt: skip
    if console:
        command += ["--console", "127.0.0.1:0"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: list[str] = []
    assert proc.stdout is not None
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)  # type: ignore[arg-type]
    reader.start()
    builds: list[float] = []
    size = 0
    browser = 0.0
    if console:
        url = None
        while url is None and proc.poll() is None:
            url = next((m.group(1) for m in map(re.compile(r"^console: (\S+)").search, lines)
                        if m), None)  # fmt: skip
            time.sleep(0.05)
        from playwright.sync_api import sync_playwright

        base, token = str(url).split("/?token=")
        with tempfile.TemporaryDirectory() as profile, sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                profile, executable_path=CHROMIUM, args=FLAGS, headless=True,
                viewport={"width": 1480, "height": 1000},
            )  # fmt: skip
            context.new_page().goto(str(url))
            cpu0, wall0 = chromium_cpu(), time.monotonic()
            while proc.poll() is None:  # the page reads its stream; we sample once a second
                time.sleep(1.0)
                try:
                    request = urllib.request.Request(
                        base + "/api/state", headers={"Authorization": f"Bearer {token}"}
                    )
                    with urllib.request.urlopen(request, timeout=2) as r:
                        body = r.read()
                    size = len(body)
                    builds.append(json.loads(body)["build_time"])
                except OSError:
                    pass  # the flight ended
            browser = (chromium_cpu() - cpu0) / (time.monotonic() - wall0)
            context.close()
    proc.wait()
    reader.join(5)
    if proc.returncode != 0:
        raise SystemExit("".join(lines[-30:]))
    summary = json.loads((out / "summary.json").read_text())
    result = {
        "scenario": summary["scenario"],
        "console": console,
        "setpoint_rate_hz": summary["setpoint_rate_hz"],
        "deadline_misses": summary["deadline_misses"],
        "min_separation": summary["min_separation"],
        "violations": summary["violations"],
        "plan_time_p50_s": summary["plan_time_s"]["p50"],
        "station_cpu_fraction": summary["cpu"]["process_fraction_of_one_core"],
    }
    result["snapshot_build_ms"] = {
        "p50": round(statistics.median(builds) * 1e3, 3) if builds else None,
        "max": round(max(builds) * 1e3, 3) if builds else None,
    }
    result["state_bytes"] = size if console else None
    result["browser_cpu_fraction"] = round(browser, 3) if console else None
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--scenario", type=Path,
                        default=ROOT / "config" / "scenarios" / "sphere24_swap.toml")  # fmt: skip
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--quick", action="store_true", help="seed_custom, 4 s, once each way")
    args = parser.parse_args()
    extra: list[str] = []
    if args.quick:
        args.scenario = ROOT / "config" / "scenarios" / "seed_custom.toml"
        args.runs = 1
        extra = ["--set", "duration=4"]
    with tempfile.TemporaryDirectory() as tmp:
        for k in range(args.runs):
            for console in (False, True):
                out = Path(tmp) / f"{'console' if console else 'plain'}-{k}"
                print(json.dumps(fly(args.scenario, out, console, extra)), flush=True)


if __name__ == "__main__":
    main()
