"""Where the setpoint streams run (`StreamHost`), and the host in the station's own process.

The station tells its host the plans (every `BookChange` of its plan book), when the flight
starts (station time 0), and when to start and stop streaming; it reads the vehicles'
fleet-frame states and stream health from the host's telemetry board, and gets the setpoints
sent back as records for its log. Two hosts:

- `gcs.streaming.process.StreamerProcess`: the streamer in a process of its own that also owns
  the vehicle links (the default for real vehicles: a stalled station cannot stop it);
- `LocalStreams`: the streamer in the station's event loop, on the station's own sessions (tests
  with in-memory vehicles and virtual time; `[station] streamer = "inprocess"`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Protocol

import numpy as np
import numpy.typing as npt

from gcs.config.station import StationConfig
from gcs.config.vehicles import VehicleConfig
from gcs.streaming.board import TelemetryBoard
from gcs.streaming.frame import VehicleFrame
from gcs.streaming.plan_book import BookChange, PlanBook
from gcs.streaming.setpoints import FeedbackGains, HoverThrustEstimator
from gcs.streaming.streamer import Streamer
from gcs.tracking.disturbance import (
    POSITION_BANDWIDTHS,
    DisturbanceObserver,
    ObserverSettings,
)
from gcs.tracking.prediction import Predictor
from gcs.vehicles.session import VehicleSession

Array = npt.NDArray[np.float64]


class SetpointLog(Protocol):
    """The station's log fields the setpoint records go to (`gcs.station.log.StationLog`)."""

    setpoint_times: list[list[float]]
    commanded: list[list[tuple[float, float, float]]]
    tracking_errors: list[list[float]]
    tracking_offsets: list[list[tuple[float, float, float]]]
    beyond_tracking_margin: int
    stalls: int
    setpoint_latencies: list[float]


LATENCY_SAMPLES = 200_000
"""Telemetry-to-setpoint latencies kept for the summary (a flight of 24 vehicles for 2 min)."""


def log_setpoint(log: SetpointLog, i: int, t: float, acceleration: tuple[float, float, float],
                 offset: tuple[float, float, float], latency: float) -> None:
    """Vehicle i's setpoint at station time t [s] into `log`: its commanded acceleration
    [m/s^2], its plan less where it was [m] (and that distance, its tracking error) and its
    latency [s] (the first `LATENCY_SAMPLES`). The one way a setpoint enters the log, from
    the station's loop (`LogRecords`) or from the streamer process's records."""
    log.setpoint_times[i].append(t)
    if len(log.setpoint_latencies) < LATENCY_SAMPLES:
        log.setpoint_latencies.append(latency)
    log.commanded[i].append(acceleration)
    log.tracking_errors[i].append(math.hypot(*offset))
    log.tracking_offsets[i].append(offset)


class LogRecords:
    """`SetpointRecords` appended to the station's log."""

    def __init__(self, log: SetpointLog) -> None:
        self.log = log

    def add(self, i: int, t: float, acceleration: Array, offset: Array, beyond: bool,
            latency: float) -> None:
        a, o = acceleration, offset
        log_setpoint(self.log, i, t, (float(a[0]), float(a[1]), float(a[2])),
                     (float(o[0]), float(o[1]), float(o[2])), latency)
        if beyond:
            self.log.beyond_tracking_margin += 1


class StreamHost(Protocol):
    """Where the setpoint streams run, as the station drives them."""

    board: TelemetryBoard

    def on_book_change(self, change: BookChange) -> None:
        """The station's plan book changed (staged, held, cleared): the streamer's follows."""

    def state_of(self, i: int) -> tuple[Array, Array]:
        """Vehicle i's fleet-frame position [m] and velocity [m/s] (NaN without data)."""

    def run(self) -> None:
        """Start the streamer's loop: states on the board from now on, no setpoints yet."""

    def set_start(self, t_start: float) -> None:
        """Station time 0 is clock time `t_start` [s]."""

    def start_streams(self) -> None:
        """Send setpoints to every vehicle in a flown state."""

    def restart(self, i: int) -> None:
        """Stream vehicle i again (an operator's resume): its session is back in a flown
        state, which every tick streams; its pause while held is not an outage."""

    async def stop_streams(self) -> None: ...

    async def published(self) -> None:
        """Return once the board holds every vehicle's state of now (after a connect)."""

    def hover_thrusts(self) -> list[float]:
        """Each vehicle's hover thrust (estimate) now."""

    def longest_stall(self) -> float:
        """[s] the streamer loop's longest pause so far."""

    def cpu_seconds(self) -> float:
        """[s] CPU time the streamer's own process has used (0: it runs in the station's)."""

    async def stop(self) -> None:
        """Stop the loop (the sessions are stopped by the station)."""


def build_streamer(
    sessions: Sequence[VehicleSession],
    vehicles: Sequence[VehicleConfig],
    config: StationConfig,
    book: PlanBook,
    board: TelemetryBoard,
    records: LogRecords | object,
    clock: Callable[[], float],
    on_stall: Callable[[float], None] | None,
) -> Streamer:
    """The streamer of `sessions` with the station's settings (one home for the wiring of the
    in-process host and the streamer process)."""
    gains = FeedbackGains(
        kp=config.kp, kd=config.kd, max_acc=config.max_acc, max_tilt=math.radians(config.max_tilt),
        lead=config.tracking_lead,
    )
    lag = config.response_lag
    lags = (lag, lag, config.response_lag_vertical)
    settings = ObserverSettings()
    if config.observe_positions:
        bandwidth, velocity_bandwidth = POSITION_BANDWIDTHS
        settings = ObserverSettings(from_positions=True, bandwidth=bandwidth,
                                    velocity_bandwidth=velocity_bandwidth)
    if max(lags) > 0:
        settings = replace(settings, lag=lag, lag_vertical=lags[2])
    observers = (
        [DisturbanceObserver(settings, i) for i in range(len(vehicles))]
        if config.estimate_acceleration_bias
        else None
    )
    return Streamer(
        sessions,
        [VehicleFrame(v, config.velocity_from_positions) for v in vehicles],
        book,
        board,
        gains,
        config.setpoint_rate,
        config.estimate_hover_thrust,
        [HoverThrustEstimator(v.hover_thrust) for v in vehicles],
        records,  # type: ignore[arg-type]
        clock,
        stall_timeout=config.stall_timeout,
        observers=observers,
        tracking_margin=config.tracking_margin,
        on_stall=on_stall,
        predictors=[Predictor(lags) for _ in vehicles] if max(lags) > 0 else None,
    )


class LocalStreams:
    """The streamer in the station's own loop, on its sessions, sharing its plan book.

    Args:
        sessions: The station's sessions.
        vehicles: Their configurations.
        config: The station's settings.
        book: The station's plan book (shared: no changes to forward).
        log: The station's log (records, stalls).
        clock: The station's clock [s].
    """

    def __init__(
        self,
        sessions: Sequence[VehicleSession],
        vehicles: Sequence[VehicleConfig],
        config: StationConfig,
        book: PlanBook,
        log: SetpointLog,
        clock: Callable[[], float],
    ) -> None:
        self.board = TelemetryBoard(len(sessions))
        self.log = log

        def stalled(silence: float) -> None:
            log.stalls += 1

        self.streamer = build_streamer(
            sessions, vehicles, config, book, self.board, LogRecords(log), clock, stalled
        )

    def on_book_change(self, change: BookChange) -> None:
        return None  # the book is shared

    def state_of(self, i: int) -> tuple[Array, Array]:
        # read now (the frame's velocity observer ignores a sample it has seen)
        return self.streamer.state(i)

    def run(self) -> None:
        self.streamer.run()

    def set_start(self, t_start: float) -> None:
        self.streamer.t_start = t_start

    def start_streams(self) -> None:
        self.streamer.start_streams()

    def restart(self, i: int) -> None:
        self.streamer.restart(i)

    async def stop_streams(self) -> None:
        await self.streamer.stop_streams()

    async def published(self) -> None:
        return None  # `state_of` reads the sessions' telemetry now

    def hover_thrusts(self) -> list[float]:
        return [h.value for h in self.streamer.hover]

    def longest_stall(self) -> float:
        return self.streamer.longest_gap

    def cpu_seconds(self) -> float:
        return 0.0

    async def stop(self) -> None:
        await self.streamer.stop()
