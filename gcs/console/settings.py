"""Where the console listens and what its token may do: `--console HOST:PORT` (off by default,
127.0.0.1 unless a host is given; port 0 picks a free one) and `--console-read-only`."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

DEFAULT_HOST = "127.0.0.1"


@dataclass(frozen=True)
class ConsoleSettings:
    """host: address to listen on; port: TCP port (0: a free one); read_only: the token shows
    the fleet but cannot command it."""

    host: str = DEFAULT_HOST
    port: int = 0
    read_only: bool = False


def parse_address(text: str) -> tuple[str, int]:
    """(host, port) from "HOST:PORT", ":PORT" or "PORT" (host 127.0.0.1), "[v6]:PORT".

    Raises:
        argparse.ArgumentTypeError: naming the value and the form expected.
    """
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = "", text
    host = host.strip("[]") or DEFAULT_HOST
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected HOST:PORT with a port in 0..65535 (0: a free one), "
            "e.g. 127.0.0.1:8765"
        )
    return host, port


def add_console_arguments(parser: argparse.ArgumentParser) -> None:
    """`--console HOST:PORT` and `--console-read-only`, as `serve` and `sim` take them."""
    parser.add_argument(
        "--console",
        type=parse_address,
        default=None,
        metavar="HOST:PORT",
        help="serve the operator console (a web page) on HOST:PORT (default host 127.0.0.1); "
        "its URL, with the access token, is printed at start",
    )
    parser.add_argument(
        "--console-read-only",
        action="store_true",
        help="the console's token shows the fleet but cannot send commands",
    )


def console_settings(args: argparse.Namespace) -> ConsoleSettings | None:
    """The settings `add_console_arguments` parsed (None: no console)."""
    address = getattr(args, "console", None)
    if address is None:
        return None
    host, port = address
    return ConsoleSettings(host, port, bool(getattr(args, "console_read_only", False)))
