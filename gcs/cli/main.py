"""The `swarm-gcs` command line: one subcommand per job, dispatched to the module that owns it.

Each subcommand module exposes `configure(parser)` and `run(args) -> int`; they are imported
lazily so `swarm-gcs plan` does not load MAVSDK. `swarm-gcs sim` is the one that needs the
simulator, the station and the planner at once: `gcs.simflight.flight` composes them.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence

# subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "plan": ("gcs.cli.plan", "fly a scenario on the ideal plant (the planning model, no MAVLink)"),
    "sim": ("gcs.cli.sim", "fly a scenario with simulated vehicles and the GCS on loopback"),
    "vehicles": ("gcs.cli.vehicles", "run a fleet of simulated MAVLink vehicles until interrupted"),
    "serve": ("gcs.cli.serve", "the ground-station daemon for real vehicles (FLEET.toml)"),
    "onboard": ("gcs.cli.onboard", "fly one drone from its companion computer (FLEET.toml)"),
    "agent": ("gcs.cli.agent", "run the planner agents of some drones over zenoh until stopped"),
    "router": ("gcs.cli.router", "a zenoh router for planner agents on several machines"),
    "scenario": ("gcs.cli.scenario", "write a generated scenario (sphere, circle, grid, random)"),
    "view": ("gcs.cli.view", "replay a finished run in the operator console (a web page)"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; only the module of `command` (if given) is imported to configure it."""
    parser = argparse.ArgumentParser(
        prog="swarm-gcs",
        description="Ground control for a quadrotor fleet on collision-free trajectories "
        "planned by distributed ADMM.",
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module_name, help_text) in COMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:
            importlib.import_module(module_name).configure(sub_parser)
        sub_parser.set_defaults(_module=module_name)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    for arg in argv:
        if arg in COMMANDS:
            return arg
        if not arg.startswith("-"):
            return None
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the console script; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(_command_of(argv))
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    module = importlib.import_module(args._module)
    return int(module.run(args))


if __name__ == "__main__":
    sys.exit(main())
