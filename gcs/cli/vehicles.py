"""``swarm-gcs vehicles``: the simulator's fleet at a scenario's start positions (or --count).

The arguments and the fleet are the simulator's (``sim.cli``); the scenario is read here, with
the planner's reader, so that one module reads scenario files and the simulator is handed plain
start positions [m] (fleet frame: x north, y east, z up).
"""

from __future__ import annotations

import argparse
import sys

from sim import cli as sim_cli

configure = sim_cli.configure


def run(args: argparse.Namespace) -> int:
    """Read the scenario, if one is given, and run the fleet; returns the exit code (0 on a
    clean stop, 2 on bad arguments or a bad scenario)."""
    from planner.exceptions import ScenarioError
    from planner.scenarios.scenario import load_scenario

    starts = None
    if args.scenario is not None and args.count is None:
        try:
            starts = load_scenario(args.scenario).starts().tolist()
        except ScenarioError as e:
            print(f"swarm-gcs vehicles: {e}", file=sys.stderr)
            return 2
    return sim_cli.run(args, starts=starts)
