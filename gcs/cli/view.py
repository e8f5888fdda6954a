"""`swarm-gcs view RUN_DIR [--console HOST:PORT]`: the operator console replaying a finished run.

Reads RUN_DIR's summary.json and trajectories.csv (and truth.csv's flight modes where `sim`
wrote it; `gcs.console.replay`), serves the console's page with a time slider on HOST:PORT
(default 127.0.0.1 and a free port), prints its URL with the access token, and runs until
SIGINT or SIGTERM.

Exit codes: 0 stopped, 2 the run directory cannot be replayed (the message names the file) or
the address cannot be listened on.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from gcs.console.settings import ConsoleSettings, parse_address

if TYPE_CHECKING:
    from gcs.console.replay import Replay

EXIT_OK = 0
EXIT_RUN_ERROR = 2


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", type=Path, help="a run directory written by `sim` or `plan`")
    parser.add_argument(
        "--console",
        type=parse_address,
        default=("127.0.0.1", 0),
        metavar="HOST:PORT",
        help="where to serve the page (default 127.0.0.1 and a free port)",
    )


def run(args: argparse.Namespace) -> int:
    from gcs.console.replay import load_replay
    from gcs.exceptions import GcsError, RunDirectoryError

    try:
        replay = load_replay(args.run_dir)
    except RunDirectoryError as e:
        print(f"swarm-gcs view: error: {e}", file=sys.stderr)
        return EXIT_RUN_ERROR
    host, port = args.console
    try:
        asyncio.run(_serve(replay, ConsoleSettings(host, port, read_only=True)))
    except GcsError as e:  # the address cannot be listened on
        print(f"swarm-gcs view: error: {e}", file=sys.stderr)
        return EXIT_RUN_ERROR
    return EXIT_OK


async def _serve(replay: Replay, settings: ConsoleSettings) -> None:
    from gcs.console.server import ConsoleServer, announce

    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    server = ConsoleServer(settings, replay=replay)
    try:
        announce(await server.start())
        await stop.wait()
    finally:
        await server.stop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
