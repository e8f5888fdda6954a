"""`swarm-gcs agent --fleet NAME --drones 0,1 [--zenoh FILE.json5] [--connect ENDPOINT]`.

Runs the planner agents of those drones (planner/agents/host.py) until SIGINT or SIGTERM: they
take each replan request of fleet NAME from zenoh, plan with their neighbours' agents over
zenoh and put their plans back (README, "Agents over zenoh", has the key expressions).

Exit codes: 0 stopped, 1 zenoh failed, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path

logger = logging.getLogger(__name__)

EXIT_OK = 0
EXIT_ZENOH_ERROR = 1
EXIT_USAGE = 2
SWITCH_INTERVAL = 0.0005
"""[s] The interpreter's thread switch interval in an agent process (Python's default 5 ms)."""


def zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """--zenoh FILE, --mode, --connect and --listen (repeatable), as zenoh's examples have them."""
    parser.add_argument("--zenoh", type=Path, default=None, metavar="FILE.json5",
                        help="zenoh config (default: config/zenoh/loopback.json5's settings: "
                        "peer, multicast scouting off)")
    parser.add_argument("--mode", choices=("peer", "client", "router"), default=None,
                        help="zenoh mode (default: the config's, else peer)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447")


def zenoh_settings(args: argparse.Namespace) -> dict[str, object]:
    settings: dict[str, object] = {}
    if getattr(args, "mode", None):
        settings["mode"] = args.mode
    if args.connect:
        settings["connect/endpoints"] = list(args.connect)
    if args.listen:
        settings["listen/endpoints"] = list(args.listen)
    return settings


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--fleet", required=True, help="fleet name (the zenoh key prefix)")
    parser.add_argument("--drones", required=True, metavar="LIST",
                        help="drone indices whose agents this process runs, e.g. 0,1 or 0-3")
    zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from planner.agents.host import AgentHost
    from planner.exceptions import TransportError
    from planner.protocol.zenoh_transport import fleet_key, open_session, parse_drones

    try:
        drones = parse_drones(args.drones)
        fleet_key(args.fleet)
    except TransportError as e:
        print(f"swarm-gcs agent: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    # zenoh's threads hand each message to Python: let them in quickly while an agent computes
    sys.setswitchinterval(SWITCH_INTERVAL)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = open_session(args.zenoh, zenoh_settings(args))
    except TransportError as e:
        print(f"swarm-gcs agent: error: {e}", file=sys.stderr)
        return EXIT_ZENOH_ERROR
    try:
        host = AgentHost(session, args.fleet, drones)
        try:
            host.serve(stop)
        finally:
            host.close()
        logger.info("agents %s stopped after %d rounds; dropped %s", drones, host.rounds,
                    dict(host.transport.drops.counts))
    finally:
        session.close()
    return EXIT_OK
