"""`swarm-gcs onboard FLEET.toml --drone I [--zenoh FILE.json5] [--connect ENDPOINT]`: drone I
flown from its companion computer.

Runs drone I's companion (gcs.onboard.companion): the MAVLink link to its own autopilot (the
vehicle's `url` in the fleet file, serial or UDP), its planner agent, its committed plan and
setpoint stream and its take-off / offboard / hold / land sequence. It plans with the other
drones' companions over zenoh, takes the mission order and goal changes from the station
(`swarm-gcs serve FLEET.toml` with `[station] execution = "onboard"`) and keeps flying when
the station goes (or holds, with `on_station_loss = "hold"`). SIGINT or SIGTERM: the vehicle
holds (lands with `land_at_end`) and the process exits.

Logs: one JSON object per line on stderr, as `serve`'s.

Exit codes: 0 stopped, 1 the flight or zenoh failed, 2 bad arguments or fleet file.
"""

from __future__ import annotations

import argparse
import logging
import sys
from dataclasses import replace
from pathlib import Path

logger = logging.getLogger("gcs.onboard")

EXIT_OK = 0
EXIT_FLIGHT_ERROR = 1
EXIT_CONFIG_ERROR = 2


def configure(parser: argparse.ArgumentParser) -> None:
    from gcs.cli.agent import zenoh_arguments

    parser.add_argument("fleet", type=Path, help="fleet file (see config/fleet.example.toml)")
    parser.add_argument("--drone", type=int, required=True, metavar="I",
                        help="this companion's drone: index of its vehicle in the fleet file")
    zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from gcs.cli.agent import zenoh_settings
    from gcs.cli.serve import _structured_logging
    from gcs.config.fleet import load_fleet_config
    from gcs.config.vehicles import DEFAULT_NETWORK
    from gcs.exceptions import FleetConfigError, GcsError
    from gcs.onboard.companion import CompanionSpec
    from gcs.onboard.runner import run_companion
    from planner.exceptions import PlannerError

    try:
        config = load_fleet_config(args.fleet)
    except FleetConfigError as e:
        print(f"swarm-gcs onboard: error: {e}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    size = len(config.vehicles)
    if not 0 <= args.drone < size:
        print(f"swarm-gcs onboard: error: --drone {args.drone}: {args.fleet} has vehicles "
              f"0..{size - 1}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    _structured_logging()
    vehicle = config.vehicles[args.drone]
    if vehicle.network is not None and vehicle.network.name == DEFAULT_NETWORK:
        # the implicit network holds every vehicle's URL: a companion opens its own only
        vehicle = replace(vehicle, network=None)
    spec = CompanionSpec(
        config.scenario, args.drone, vehicle, config.station, config.name,
        None if args.zenoh is None else str(args.zenoh), tuple(zenoh_settings(args).items()),
    )
    logger.info("companion of drone %d of fleet %r (%s)", args.drone, config.name,
                config.vehicles[args.drone].url)
    try:
        run_companion(spec)
    except (GcsError, PlannerError) as e:
        logger.error("%s", e)
        return EXIT_FLIGHT_ERROR
    return EXIT_OK
