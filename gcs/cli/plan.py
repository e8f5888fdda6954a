"""`swarm-gcs plan SCENARIO [--out DIR] [--set KEY=VALUE ...]`: fly a scenario on the ideal plant.

The ideal plant is the planning model itself (no MAVLink, no simulator): `planner.mpc.fly_ideal`
replans every replan_period and executes the plans exactly. Writes summary.json,
trajectories.csv, trajectories.png and separation.png to DIR (default runs/<name>-<timestamp>/).

Exit codes: 0 done, 1 the planner failed, 2 the scenario (or an override) is invalid.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from gcs.exceptions import GcsError
from planner.exceptions import PlannerError, ScenarioError

EXIT_OK = 0
EXIT_PLANNER_ERROR = 1
EXIT_SCENARIO_ERROR = 2


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file (see config/scenarios/)")
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        metavar="DIR",
        help="output directory (default: runs/<name>-<YYYYmmdd-HHMMSS>/)",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario value (repeatable), e.g. --set graph.kind=none",
    )
    parser.add_argument(
        "--planners",
        choices=("inprocess", "processes"),
        default="inprocess",
        help="where the agents run: all in this process (default), or one `swarm-gcs agent` "
        "process per drone over zenoh on loopback",
    )


def run(args: argparse.Namespace) -> int:
    # Heavy imports here, so `swarm-gcs --help` and the other subcommands stay fast.
    from rich.console import Console

    from planner.scenarios.scenario import load_scenario

    err = Console(stderr=True)
    try:
        scenario = load_scenario(args.scenario, overrides=args.overrides)
    except ScenarioError as e:
        print(f"swarm-gcs plan: error: {e}", file=sys.stderr)
        return EXIT_SCENARIO_ERROR

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from gcs.results import plots
    from gcs.results import summary as results
    from planner import mpc

    out = args.out if args.out is not None else results.default_run_dir(scenario.name)
    for warning in scenario.warnings:
        err.print(f"[yellow]warning:[/] {warning}", highlight=False)

    progress = Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err,
        transient=False,
    )
    task = progress.add_task(f"{scenario.name}: replans", total=None)

    def on_progress(done: int, total: int) -> None:
        progress.update(task, completed=done, total=total)

    try:
        with progress:
            if getattr(args, "planners", "inprocess") == "processes":
                flight = fly_with_agent_processes(scenario, on_progress)
            else:
                flight = mpc.fly_ideal(scenario, progress=on_progress)
    except (PlannerError, GcsError) as e:
        print(f"swarm-gcs plan: planner error: {e}", file=sys.stderr)
        return EXIT_PLANNER_ERROR

    plans = flight.fleet_plans
    summary = results.build_summary(
        scenario,
        flight.t,
        flight.positions,
        plan_times_s=[fp.wall_time for fp in plans],
        iterations=[fp.iterations for fp in plans],
        fallbacks=sum(len(fp.fallbacks) for fp in plans),
        replans=len(plans),
        uncertified=sum(len(fp.uncertified) for fp in plans),
        messages_lost=sum(fp.messages_lost for fp in plans),
    )
    out.mkdir(parents=True, exist_ok=True)
    delta = scenario.planner.min_separation
    results.write_summary_json(out / "summary.json", summary)
    results.write_trajectories_csv(
        out / "trajectories.csv",
        flight.t,
        flight.positions,
        flight.velocities,
        flight.accelerations,
    )
    plots.plot_trajectories(out / "trajectories.png", scenario, flight.positions, delta)
    plots.plot_separation(out / "separation.png", flight.t, flight.positions, delta)

    Console().print(summary_table(summary))
    print(f"wrote summary.json, trajectories.csv, trajectories.png, separation.png to {out}")
    return EXIT_OK


IDEAL_BUDGET = 30.0
"""[s] The agents' time per round on the ideal plant, where time does not run while planning:
long enough that no wait is ever cut, so the plans are the in-process ones."""


def fly_with_agent_processes(scenario: Any, progress: Any = None,
                             budget: float = IDEAL_BUDGET) -> Any:
    """`planner.mpc.fly_ideal` with one agent process per drone over zenoh on loopback; the
    processes are stopped at the end, however it ends."""
    from gcs.planning.agent_processes import loopback_fleet
    from planner import mpc

    fleet, processes = loopback_fleet(scenario.planner, "plan", scenario.size, budget)
    try:
        processes.start()
        fleet.wait_for_agents()
        return mpc.fly_ideal(scenario, progress=progress, planner=fleet)
    finally:
        processes.stop()
        fleet.close_blocking()


def summary_table(summary: dict[str, Any]) -> Any:
    """A rich table of the summary.json values, separation and goals coloured by pass/fail."""
    from rich.markup import escape
    from rich.table import Table

    from gcs.results.summary import shown

    required = summary["min_separation_required"]
    separation = summary["min_separation"]
    safe = separation is None or separation >= required
    reached = summary["reached"]
    plan_time = summary["plan_time_s"]
    iterations = summary["admm_iterations"]
    ms = {k: None if v is None else 1e3 * v for k, v in plan_time.items()}

    table = Table(title=f"{summary['scenario']}: {summary['drones']} drones")
    table.add_column("metric")
    table.add_column("value", justify="right")

    def add(label: str, value: str) -> None:
        table.add_row(escape(label), value)  # labels hold units in brackets, not markup

    add("duration [s]", shown(summary["duration"], 2))
    colour = "green" if safe else "red"
    add("min separation [m]", f"[{colour}]{shown(separation)}[/] (required {required:g})")
    colour = "green" if summary["violations"] == 0 else "red"
    add("violations (pair-samples)", f"[{colour}]{summary['violations']}[/]")
    colour = "green" if all(reached) else "red"
    add("goals reached", f"[{colour}]{sum(reached)}/{len(reached)}[/]")
    errors = summary["goal_error"]
    add("max goal error [m]", shown(max(errors) if errors else None))
    add("replans", str(summary["replans"]))
    add(
        "replan wall time [ms] p50 / p99 / max",
        f"{shown(ms['p50'], 1)} / {shown(ms['p99'], 1)} / {shown(ms['max'], 1)}",
    )
    add(
        "ADMM iterations mean / max",
        f"{shown(iterations['mean'], 1)} / {shown(iterations['max'], 0)}",
    )
    colour = "green" if summary["fallbacks"] == 0 else "yellow"
    add("fallbacks (drone-rounds)", f"[{colour}]{summary['fallbacks']}[/]")
    colour = "green" if summary.get("uncertified", 0) == 0 else "red"
    add("uncertified (drone-rounds)", f"[{colour}]{summary.get('uncertified', 0)}[/]")
    add("messages lost", str(summary.get("messages_lost", 0)))
    excess = summary.get("area_excess")
    if excess is not None:
        colour = "green" if excess <= 1e-6 else "red"
        add("flight area: worst excess [m]", f"[{colour}]{shown(excess)}[/] (<= 0: inside)")
    off = summary.get("off_path") or []
    if off:
        add("largest distance off a path [m]", shown(max(off)))
        add("rounds stuck (all drones)", str(sum(summary.get("rounds_stuck") or [])))
    return table
