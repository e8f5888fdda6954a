"""`swarm-gcs sim SCENARIO [--out DIR] [--set KEY=VALUE ...]`: the fleet flown in the simulator.

Flies the scenario with simulated vehicles, the planner and the ground station on loopback
(`gcs.simflight.flight.fly_scenario`), in real time with a live view, then writes to DIR (default
runs/<name>-<timestamp>/):

- summary.json: the planner summary's keys computed from the simulator's truth, plus
  tracking_error [m] {"p50", "max"} (|planned - flown| at each setpoint), setpoint_rate_hz
  (the lowest over the vehicles still flown: setpoints the station sent during the flight, per
  second), deadline_misses, lost_vehicles, cpu;
- truth.csv (the simulator's truth log, NED), trajectories.csv (fleet frame);
- trajectories.png, separation.png (from the flown truth), acceleration.png (commanded
  against actual acceleration per axis, the seed's fig. 3);
- vehicle<i>.tlog per vehicle (pymavlink / MAVExplorer).

`--console HOST:PORT` serves the operator console while flying (`gcs.console`).

Exit codes: 0 flown, 1 the flight failed, 2 the scenario (or an override) is invalid.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from pathlib import Path
from typing import Any

from gcs.console.settings import add_console_arguments, console_settings
from planner.exceptions import ScenarioError

EXIT_OK = 0
EXIT_FLIGHT_ERROR = 1
EXIT_SCENARIO_ERROR = 2
EXIT_INTERRUPTED = 130
"""Ctrl-C (128 + SIGINT, as a shell reports it)."""


# --- command line ------------------------------------------------------------------------------


def configure(parser: argparse.ArgumentParser) -> None:
    from gcs.cli.plan import configure as scenario_arguments

    scenario_arguments(parser)  # SCENARIO, --out, --set, --planners: as `swarm-gcs plan`
    parser.add_argument(
        "--no-live", action="store_true", help="no live terminal view (for logs and CI)"
    )
    parser.add_argument(
        "--base-port",
        type=int,
        default=None,
        metavar="PORT",
        help="vehicle i sends to 127.0.0.1:PORT+i, a GCS copy to PORT+M (default: free ports)",
    )
    parser.add_argument(
        "--execution", choices=("central", "onboard"), default="central",
        help="central: the station streams every vehicle's setpoints; onboard: one companion "
        "process per drone flies it, the station supervises over zenoh (gcs.onboard)",
    )
    add_console_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from planner.scenarios.scenario import load_scenario

    try:
        scenario = load_scenario(args.scenario, overrides=args.overrides)
    except ScenarioError as e:
        print(f"swarm-gcs sim: error: {e}", file=sys.stderr)
        return EXIT_SCENARIO_ERROR
    from gcs.results.summary import default_run_dir

    out = args.out or default_run_dir(scenario.name)
    live = not getattr(args, "no_live", False) and sys.stdout.isatty()
    from gcs.config.station import StationConfig
    from gcs.simflight.flight import FLIGHT_ERRORS, fly_scenario

    base_port = getattr(args, "base_port", None)
    if base_port is not None and not 1024 <= base_port <= 65535 - scenario.size:
        print(f"swarm-gcs sim: error: --base-port {base_port}: expected a port in 1024.."
              f"{65535 - scenario.size} (one per vehicle from there)", file=sys.stderr)  # fmt: skip
        return EXIT_SCENARIO_ERROR
    if getattr(args, "execution", "central") == "onboard":  # what onboard cannot do, said
        unused = [option for option, given in (
            ("--console", console_settings(args) is not None),
            ("--base-port", base_port is not None),
            ("--planners", getattr(args, "planners", "inprocess") != "inprocess"),
        ) if given]  # fmt: skip
        if unused:
            print(f"swarm-gcs sim: error: {', '.join(unused)}: not available with --execution "
                  "onboard (each companion plans and streams its own drone; the console does "
                  "not show an onboard fleet yet)", file=sys.stderr)  # fmt: skip
            return EXIT_SCENARIO_ERROR
    station = StationConfig(planners=getattr(args, "planners", "inprocess"))
    try:
        if getattr(args, "execution", "central") == "onboard":
            from gcs.simflight.onboard_flight import fly_onboard

            summary = asyncio.run(fly_onboard(scenario, out, station_config=station))
        else:
            summary = asyncio.run(fly_scenario(scenario, out, live=live, station_config=station,
                                               base_port=base_port,
                                               console=console_settings(args)))
    except FLIGHT_ERRORS as e:
        print(f"swarm-gcs sim: error: {e}", file=sys.stderr)
        return EXIT_FLIGHT_ERROR
    except KeyboardInterrupt:  # the simulator and the planner were stopped on the way out
        print(f"swarm-gcs sim: interrupted: no summary; the truth and the .tlogs flown so far "
              f"are in {out}", file=sys.stderr)
        return EXIT_INTERRUPTED
    _print_summary(summary, out)
    return EXIT_OK


def _print_summary(summary: dict[str, Any], out: Path) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from gcs.results.summary import shown

    table = Table(title=f"{summary['scenario']}: flown in the simulator")
    table.add_column("metric")
    table.add_column("value", justify="right")
    tracking, plan_time = summary["tracking_error"], summary["plan_time_s"]
    rows = [
        ("drones", summary["drones"]),
        ("min separation [m]", shown(summary["min_separation"])),
        ("required [m]", summary["min_separation_required"]),
        ("violations", summary["violations"]),
        ("max goal error [m]", shown(max(summary["goal_error"]))),
        ("reached", f"{sum(summary['reached'])}/{summary['drones']}"),
        ("steady-state error at goal, max [m]", _largest(summary["steady_state_error"])),
        ("setpoint rate [Hz]", shown(summary["setpoint_rate_hz"], 1)),
        (
            "tracking error p50/max [m]",
            f"{shown(tracking['p50'])}/{shown(tracking['max'])}",
        ),
        ("setpoints beyond the tracking margin", summary["beyond_tracking_margin"]),
        ("farthest from its plan", _worst(summary["worst_tracking"])),
        ("margins widened / widest [m]",
         f"{summary.get('margins_widened', 0)} / {shown(summary.get('widest_margin', 0.0))}"),
        ("replans / deadline misses", f"{summary['replans']} / {summary['deadline_misses']}"),
        (
            "plan time p50/max [ms]",
            f"{shown(plan_time['p50'], 1, 1e3)}/{shown(plan_time['max'], 1, 1e3)}",
        ),
        ("lost vehicles", len(summary["lost_vehicles"])),
        ("fallbacks / uncertified (drone-rounds)",
         f"{summary['fallbacks']} / {summary['uncertified']}"),
        ("planner messages lost", summary["messages_lost"]),
    ]
    for name, value in rows:
        table.add_row(escape(name), str(value))
    console = Console()
    console.print(table)
    console.print(f"results in {out}")


def _largest(values: list[float | None]) -> str:
    """The largest of the known values, with how many are unknown."""
    known = [v for v in values if v is not None]
    text = f"{max(known):.3f}" if known else "-"
    missing = len(values) - len(known)
    return text + (f" ({missing} not settled)" if missing else "")


def _worst(worst: dict[str, Any] | None) -> str:
    if worst is None:
        return "-"
    return f"vehicle {worst['vehicle']}, {worst['error']:.2f} m at t={worst['t']:.2f} s"
