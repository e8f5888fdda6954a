"""`swarm-gcs serve FLEET.toml`: the ground-station daemon for real vehicles.

Reads and validates the fleet file (exit 2 with the file, key and what was expected, before any
vehicle is touched), connects to every vehicle, takes off the landed ones, flies the missions
with the planner, and runs until stopped (or for `duration` seconds when the file sets one).
SIGINT or SIGTERM end it cleanly: the setpoint streams stop and every vehicle still flown is
switched to HOLD (or lands, with `station.land_at_end`). Goals can be changed while flying on
zenoh (see `gcs.station.operator.goals`: key `swarm-gcs/<name>/goal/<i>`, payload JSON [x, y, z]).

`--console HOST:PORT` serves the operator console (`gcs.console`; its URL with the access token
is printed on stdout at start), `--console-read-only` without commands.

Logs are structured: one JSON object per line on stderr (ts, level, logger, msg), and a status
line (`gcs.serve` logger) every `STATUS_PERIOD` seconds.

Exit codes: 0 stopped cleanly, 1 a vehicle or the planner failed (or could not be restarted),
or the station stalled and handed its vehicles to their failsafe, 2 the fleet file is invalid.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import signal
import sys
import time
from pathlib import Path
from typing import Any

from gcs.config.fleet import FleetConfig
from gcs.console.settings import ConsoleSettings, add_console_arguments, console_settings
from gcs.exceptions import FleetConfigError, GcsError

logger = logging.getLogger("gcs.serve")

EXIT_OK = 0
EXIT_FLIGHT_ERROR = 1
EXIT_CONFIG_ERROR = 2
STATUS_PERIOD = 5.0
"""[s] Between two status log lines."""


class JsonLogFormatter(logging.Formatter):
    """One JSON object per log record: ts (ISO 8601 UTC), level, logger, msg (+ exc)."""

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
        }
        if record.exc_info:
            entry["exc"] = self.formatException(record.exc_info)
        return json.dumps(entry)


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("fleet", type=Path, help="fleet file (see config/fleet.example.toml)")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="stop after S seconds of flight (default: the file's duration, else until stopped)",
    )
    add_console_arguments(parser)


def _structured_logging() -> None:
    root = logging.getLogger()
    if not root.handlers:
        root.addHandler(logging.StreamHandler(sys.stderr))
    for handler in root.handlers:
        handler.setFormatter(JsonLogFormatter())
    if root.level > logging.INFO or root.level == logging.NOTSET:
        root.setLevel(logging.INFO)
    logging.getLogger("mavsdk").setLevel(logging.WARNING)


def run(args: argparse.Namespace) -> int:
    from gcs.config.fleet import load_fleet_config

    try:
        config = load_fleet_config(args.fleet)
    except FleetConfigError as e:
        print(f"swarm-gcs serve: error: {e}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    _structured_logging()
    duration = args.duration if args.duration is not None else config.duration
    if config.station.execution == "onboard":
        if console_settings(args) is not None:  # not silently without the console asked for
            print('swarm-gcs serve: error: --console: not available with [station] execution = '
                  '"onboard" yet (the station logs the companions\' reports every 5 s); run '
                  'without --console, or with execution = "central"', file=sys.stderr)
            return EXIT_CONFIG_ERROR
        try:
            asyncio.run(serve_onboard(config, duration))
        except GcsError as e:
            logger.error("%s", e)
            return EXIT_FLIGHT_ERROR
        return EXIT_OK
    try:
        station = asyncio.run(serve(config, duration=duration, console=console_settings(args)))
    except GcsError as e:
        logger.error("%s", e)
        return EXIT_FLIGHT_ERROR
    resumed = {i for i, _ in station.log.resumed}
    left_out = sorted({f[0] for f in station.log.failsafes if f[3] == "station"} - resumed)
    if left_out:
        logger.error(
            "vehicles %s went to their own failsafe when the station or its link was out and "
            "were not taken back (resume_after_failsafe = %s)",
            left_out, config.station.resume_after_failsafe,
        )  # fmt: skip
        return EXIT_FLIGHT_ERROR
    return EXIT_OK


async def serve(
    config: FleetConfig,
    duration: float | None = None,
    stop: asyncio.Event | None = None,
    console: ConsoleSettings | None = None,
) -> Any:
    """Fly the fleet until `stop` is set, SIGINT/SIGTERM arrives or `duration` [s] has passed,
    with the operator console on `console`'s address if given.

    Returns the (stopped) `GroundStation`, for its log and mission.
    """
    from gcs.station.ground_station import GroundStation
    from gcs.station.operator.goals import GoalListener

    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    installed = _stop_on_signals(loop, stop)
    # the station builds its planner once the vehicles have reported their accuracy
    station = GroundStation(config.scenario, config.vehicles, config.station, fleet=config.name)
    listener: GoalListener | None = None
    server: Any = None  # the console's
    logger.info(
        "serving fleet %r: %d vehicles from %s", config.name, len(config.vehicles), config.source
    )
    try:
        if config.station.zenoh:
            settings = {}
            if config.station.zenoh_listen:
                settings["listen/endpoints"] = json.dumps([config.station.zenoh_listen])
            listener = GoalListener(config.name, station.size, station.set_goal, settings)
            listener.start()
        if console is not None:
            from gcs.console.server import ConsoleServer, announce  # aiohttp only when asked

            server = ConsoleServer(console, station=station)
            announce(await server.start())
        starting = asyncio.create_task(station.start())
        stopped = asyncio.create_task(stop.wait())
        await asyncio.wait({starting, stopped}, return_when=asyncio.FIRST_COMPLETED)
        if not starting.done():
            logger.warning("stopped while starting: vehicles already flown go to hold")
            starting.cancel()
            await asyncio.gather(starting, return_exceptions=True)
        else:
            starting.result()  # a start failure is raised here
            status = asyncio.create_task(_status(station))
            flight = asyncio.create_task(station.fly(duration))
            await asyncio.wait({flight, stopped}, return_when=asyncio.FIRST_COMPLETED)
            for task in (flight, status):
                task.cancel()
            await asyncio.gather(flight, status, return_exceptions=True)
            if flight.done() and not flight.cancelled() and flight.exception() is not None:
                raise flight.exception()  # type: ignore[misc]  # the finally holds the fleet
        stopped.cancel()
        await station.finish()
        stall = station.log.longest_stall
        logger.info(
            "done: %d replans, %d deadline misses, %d lost, %d failsafes, %d resumed, %d "
            "stalls, longest stall %.2f s (station) / %.2f s (streamer), %d setpoints beyond "
            "the tracking margin, estimation margin %.2f m, steady-state error at goal %s m",
            station.log.replans,
            station.log.deadline_misses,
            len(station.log.lost),
            len(station.log.failsafes),
            len(station.log.resumed),
            station.log.stalls,
            stall["station"],
            stall["streamer"],
            station.log.beyond_tracking_margin,
            station.log.estimation_margin,
            station.log.steady_state_errors(),
        )
    finally:
        if station.state not in ("finishing", "done"):
            # A start or flight failure: whatever was flown holds before the links close.
            try:
                await station.finish()
            except Exception:
                logger.exception("holding the fleet after a failure failed")
        if listener is not None:
            listener.stop()
        if server is not None:
            await server.stop()
        await station.stop()
        for sig in installed:
            loop.remove_signal_handler(sig)
    return station


async def serve_onboard(config: FleetConfig, duration: float | None = None,
                        stop: asyncio.Event | None = None) -> Any:
    """`[station] execution = "onboard"`: no vehicle link; the companions (`swarm-gcs onboard`)
    fly, this station orders and watches them over zenoh (gcs.onboard.supervisor) on
    `zenoh_listen`. Returns the closed `Supervisor`."""
    from gcs.onboard.supervisor import supervise
    from planner.exceptions import TransportError
    from planner.protocol.zenoh_transport import open_session

    stop = stop or asyncio.Event()
    loop = asyncio.get_running_loop()
    installed = _stop_on_signals(loop, stop)
    settings: dict[str, Any] = {}
    if config.station.zenoh_listen:
        settings["listen/endpoints"] = [config.station.zenoh_listen]
    if config.station.zenoh_connect:
        settings["connect/endpoints"] = [config.station.zenoh_connect]
    try:
        session = open_session(config.station.zenoh_config or None, settings)
    except TransportError as e:
        raise GcsError(str(e)) from e
    logger.info("supervising fleet %r: %d companions, zenoh on %s", config.name,
                len(config.vehicles), config.station.zenoh_listen or "zenoh's defaults")
    try:
        return await supervise(session, config.name, len(config.vehicles),
                               config.station.ready_timeout, duration, stop,
                               config.station.land_at_end)
    finally:
        session.close()
        for sig in installed:
            loop.remove_signal_handler(sig)


def _stop_on_signals(loop: asyncio.AbstractEventLoop, stop: asyncio.Event) -> list[signal.Signals]:
    """SIGINT and SIGTERM set `stop`; the signals installed (none off the main thread)."""
    installed: list[signal.Signals] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            loop.add_signal_handler(sig, _on_signal, stop, sig)
            installed.append(sig)
        except (NotImplementedError, RuntimeError):  # not the main thread
            pass
    return installed


def _on_signal(stop: asyncio.Event, sig: signal.Signals) -> None:
    logger.warning("%s received: holding the fleet and stopping", signal.Signals(sig).name)
    stop.set()


async def _status(station: Any) -> None:
    while True:
        await asyncio.sleep(STATUS_PERIOD)
        positions, _ = station.states()
        goals = station.mission.targets()
        distances = [
            round(float(((positions[i] - goals[i]) ** 2).sum() ** 0.5), 3)
            for i in range(station.size)
        ]
        logger.info(
            "t=%.1f s states=%s positions_m=%s to_target_m=%s steady_state_m=%s "
            "replan_ms=%.1f misses=%d",
            station.time(),
            [link.state.value for link in station.links],
            [[round(float(c), 2) for c in p] for p in positions],
            distances,
            station.log.steady_state_errors(),
            station.last_plan_time * 1e3,
            station.log.deadline_misses,
        )
