"""``swarm-gcs vehicles``: run a fleet of simulated MAVLink vehicles until interrupted.

    swarm-gcs vehicles (SCENARIO | --count M) [--host H] [--base-port P] [--spawn hover|ground]
                       [--truth-log FILE.csv] [--gcs-port Q]

Vehicle i has system id ``i % 254 + 1`` (ids repeat from vehicle 254 on; each vehicle has its
own port) and sends to ``H:P+i`` (connect with ``udpin://H:P+i``).
SIGINT or SIGTERM stop it cleanly (sockets closed, truth log flushed). Heavy modules are
imported in :func:`run`, so the dispatcher can build its parser cheaply.

The simulator reads no scenario files: ``swarm-gcs vehicles SCENARIO`` (``gcs.cli.vehicles``)
reads the scenario and calls :func:`run` with its start positions; ``python -m sim.cli`` takes
``--count M`` only.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Sequence


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``vehicles`` arguments to ``parser``."""
    parser.add_argument(
        "scenario",
        nargs="?",
        help="scenario TOML: vehicle i spawns at [[drones]] i's start (read by swarm-gcs vehicles)",
    )
    parser.add_argument(
        "--count", type=int, help="number of vehicles without a scenario (grid 1 m apart)"
    )
    parser.add_argument("--host", default="127.0.0.1", help="address the vehicles send to")
    parser.add_argument(
        "--base-port", type=int, default=14540, help="vehicle i sends to BASE_PORT + i"
    )
    parser.add_argument(
        "--gcs-port", type=int, default=None, help="also send to this port (e.g. 14550, QGC)"
    )
    parser.add_argument(
        "--spawn",
        choices=("hover", "ground"),
        default="hover",
        help="hover: airborne, armed, HOLD; ground: landed, disarmed",
    )
    parser.add_argument(
        "--origin-altitude",
        type=float,
        default=0.0,
        help="height [m] of the scenario's fleet origin above the simulated ground (default 0)",
    )
    parser.add_argument("--truth-log", default=None, help="CSV of the true states at 50 Hz")
    parser.add_argument(
        "--duration", type=float, default=None, help="stop after this many seconds (default: run"
        " until interrupted)"
    )
    parser.add_argument("--seed", type=int, default=None, help="seed of gusts and noise")


def run(args: argparse.Namespace, starts: Iterable[Sequence[float]] | None = None) -> int:
    """Run the fleet; returns the exit code (0 on a clean stop, 2 on bad arguments).

    Args:
        args: The parsed ``vehicles`` arguments.
        starts: With a SCENARIO, its start positions [m] in the fleet frame (x north, y east,
            z up), read by the caller; vehicle i spawns at start i.
    """
    import asyncio
    import logging

    from sim.exceptions import SimError
    from sim.fleet import SimFleet, VehicleParams
    from sim.spawns import grid_spawns, spawns_from_starts
    from sim.vehicle import SYSTEM_IDS

    log = logging.getLogger("sim.cli")
    airborne = args.spawn == "hover"
    try:
        if (args.scenario is None) == (args.count is None):
            raise SimError("give either a SCENARIO file or --count M, not both or neither")
        if args.scenario is not None:
            if starts is None:
                raise SimError(
                    f"{args.scenario}: the simulator reads no scenario files; run "
                    f"`swarm-gcs vehicles {args.scenario}`, or give --count M"
                )
            spawns = spawns_from_starts(
                starts, airborne=airborne, origin_altitude=args.origin_altitude
            )
        else:
            if args.count < 1:
                raise SimError(f"--count {args.count}: expected at least 1 vehicle")
            spawns = grid_spawns(args.count, airborne=airborne)
        fleet = SimFleet(
            spawns,
            params=VehicleParams(seed=args.seed),
            host=args.host,
            base_port=args.base_port,
            gcs_port=args.gcs_port,
            truth_log=args.truth_log,
        )
    except SimError as e:
        print(f"swarm-gcs vehicles: {e}", file=sys.stderr)
        return 2

    async def serve() -> None:
        import signal

        loop = asyncio.get_running_loop()
        done = asyncio.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, done.set)
        try:
            async with fleet:
                print(
                    f"{len(fleet)} vehicles: sysid 1..{min(len(fleet), SYSTEM_IDS)} -> "
                    f"udp {args.host}:{args.base_port}..{args.base_port + len(fleet) - 1}"
                    + (f" and :{args.gcs_port}" if args.gcs_port else ""),
                    flush=True,
                )
                try:
                    await asyncio.wait_for(done.wait(), timeout=args.duration)
                except TimeoutError:
                    pass
                log.info("stopping after %.1f s", fleet.sim_time)
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)

    try:
        asyncio.run(serve())
    except SimError as e:
        print(f"swarm-gcs vehicles: {e}", file=sys.stderr)
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m sim.cli ...``: the same as ``swarm-gcs vehicles ...``."""
    import logging

    parser = argparse.ArgumentParser(prog="swarm-gcs vehicles", description=__doc__)
    parser.add_argument("-v", "--verbose", action="count", default=0)
    configure(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=30 - 10 * min(args.verbose, 2),
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
