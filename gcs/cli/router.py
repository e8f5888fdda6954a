"""`swarm-gcs router [--listen tcp/0.0.0.0:7447] [--zenoh FILE.json5]`: a zenoh router.

For runs across machines where peers cannot reach each other directly: the station and the
agents connect to it (config/zenoh/router.json5 shows one with user/password authentication).
No zenohd binary is needed: a Python zenoh session in router mode routes. Runs until SIGINT or
SIGTERM.

`--acl FLEET.toml` adds onboard execution's access control for that fleet
(gcs/onboard/access.py): each user puts only its own keys.

Exit codes: 0 stopped, 1 zenoh failed, 2 a bad fleet file for --acl.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading
from pathlib import Path

logger = logging.getLogger(__name__)

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def configure(parser: argparse.ArgumentParser) -> None:
    from gcs.cli.agent import zenoh_arguments

    zenoh_arguments(parser)
    parser.add_argument(
        "--acl", type=Path, default=None, metavar="FLEET.toml",
        help="onboard execution's access control for that fleet: user drone<i> puts only "
        "drone i's keys, user station only the mission and goals (gcs.onboard.access); "
        "needs --zenoh with user/password authentication (config/zenoh/router.json5)",
    )


def run(args: argparse.Namespace) -> int:
    from gcs.cli.agent import zenoh_settings
    from planner.exceptions import TransportError
    from planner.protocol.zenoh_transport import open_session

    settings: dict[str, object] = {**zenoh_settings(args), "mode": "router"}
    if getattr(args, "acl", None) is not None:
        from gcs.config.fleet import load_fleet_config
        from gcs.exceptions import FleetConfigError
        from gcs.onboard.access import fleet_access_control

        try:
            fleet = load_fleet_config(args.acl)
        except FleetConfigError as e:
            print(f"swarm-gcs router: error: {e}", file=sys.stderr)
            return 2
        if args.zenoh is None:
            print("swarm-gcs router: error: --acl needs --zenoh FILE.json5 with user/password "
                  "authentication (see config/zenoh/router.json5)", file=sys.stderr)
            return 2
        settings["access_control"] = fleet_access_control(fleet.name, len(fleet.vehicles))
    if args.zenoh is None and not args.listen:
        settings["listen/endpoints"] = [DEFAULT_LISTEN]
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = open_session(args.zenoh, settings)
    except TransportError as e:
        print(f"swarm-gcs router: error: {e}", file=sys.stderr)
        return 1
    print(f"zenoh router {session.zid()} running", flush=True)
    try:
        while not stop.wait(0.5):
            pass
    finally:
        session.close()
    return 0
