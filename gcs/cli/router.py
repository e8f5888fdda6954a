"""`swarm-gcs router [--listen tcp/0.0.0.0:7447] [--zenoh FILE.json5]`: a zenoh router.

For runs across machines where peers cannot reach each other directly: the station and the
agents connect to it (config/zenoh/router.json5 shows one with user/password authentication).
No zenohd binary is needed: a Python zenoh session in router mode routes. Runs until SIGINT or
SIGTERM.

Exit codes: 0 stopped, 1 zenoh failed.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

logger = logging.getLogger(__name__)

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def configure(parser: argparse.ArgumentParser) -> None:
    from gcs.cli.agent import zenoh_arguments

    zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from gcs.cli.agent import zenoh_settings
    from planner.exceptions import TransportError
    from planner.protocol.zenoh_transport import open_session

    settings = {**zenoh_settings(args), "mode": "router"}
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
