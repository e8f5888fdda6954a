"""The telemetry a `VehicleLink` follows: one MAVSDK subscription per topic, each with the
function that stores its latest sample in the link's `Telemetry` (positions and velocities in
NED, the global position, the estimate's accuracy, raw GPS for the drift correction, modes,
armed and landed states, and the autopilot adapter's own messages).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import AsyncIterator, Callable, Iterable
from typing import Any

import numpy as np

from gcs.estimation.gps_correction import GpsCorrection
from gcs.vehicles.autopilots import Autopilot
from gcs.vehicles.autopilots.mavsdk_channel import message_observer
from gcs.vehicles.session import Telemetry

logger = logging.getLogger(__name__)

Topic = tuple[str, AsyncIterator[Any], Callable[[Any], None]]
"""A topic's name, MAVSDK's stream of its samples and what stores each."""


def follow(topics: Iterable[Topic], index: int) -> list[asyncio.Task[None]]:
    """Vehicle `index`'s tasks, one per topic, each storing the latest sample (its owner
    cancels them)."""
    return [asyncio.create_task(_follow(index, name, stream, store), name=f"link{index}-{name}")
            for name, stream, store in topics]  # fmt: skip


async def _follow(index: int, name: str, stream: AsyncIterator[Any],
                  store: Callable[[Any], None]) -> None:
    try:
        async for sample in stream:
            store(sample)
    except asyncio.CancelledError:
        raise
    except Exception:  # a broken topic is logged; silence then makes the vehicle lost
        logger.exception("vehicle %d: telemetry %s ended", index, name)


def telemetry_topics(
    t: Any,
    direct: Any,
    autopilot: Autopilot,
    system_id: int,
    telemetry: Telemetry,
    clock: Callable[[], float],
    correction: GpsCorrection | None,
    subscribe_attitude: bool,
) -> list[Topic]:
    """The topics of one vehicle.

    Args:
        t: Its MAVSDK `TelemetryAsync` plugin.
        direct: Its `MavlinkDirectAsync` plugin (the adapter's own messages).
        clock: Monotonic clock [s] of every timestamp.
        correction: The GPS drift correction to feed raw fixes (None: not followed).
        subscribe_attitude: Also follow the attitude (50 Hz more samples).
    """

    def position_velocity(data: Any) -> None:
        p, v = data.position, data.velocity
        now = clock()
        telemetry.position_ned = np.array([p.north_m, p.east_m, p.down_m])
        telemetry.velocity_ned = np.array([v.north_m_s, v.east_m_s, v.down_m_s])
        telemetry.position_time = now
        telemetry.last_update = now
        telemetry.samples += 1

    def position(data: Any) -> None:
        telemetry.global_position = (
            data.latitude_deg,
            data.longitude_deg,
            data.absolute_altitude_m,
        )

    def odometry(data: Any) -> None:
        # upper triangle of the 6x6 pose covariance: x, y, z variances at 0, 6, 11
        cov = data.pose_covariance.covariance_matrix
        if len(cov) >= 12 and all(math.isfinite(cov[k]) for k in (0, 6, 11)):
            telemetry.position_accuracy = math.sqrt(max(cov[0] + cov[6] + cov[11], 0.0))

    fix_type = [0]  # of the latest GPS_RAW_INT (MAVSDK's RawGps does not carry it)

    def gps_info(data: Any) -> None:
        fix_type[0] = int(data.fix_type)

    def raw_gps(data: Any) -> None:
        if correction is not None:
            fix = (data.latitude_deg, data.longitude_deg, data.absolute_altitude_m)
            telemetry.gps_correction = correction.observe(
                clock(), fix, telemetry.global_position, fix_type[0]
            )

    def attitude(data: Any) -> None:
        telemetry.roll = math.radians(data.roll_deg)
        telemetry.pitch = math.radians(data.pitch_deg)
        telemetry.yaw = math.radians(data.yaw_deg)
        telemetry.last_update = clock()

    def flight_mode(mode: Any) -> None:
        if not autopilot.names_modes:  # else the adapter reads it from the HEARTBEAT
            telemetry.flight_mode = getattr(mode, "name", str(mode))

    def armed(value: Any) -> None:
        telemetry.armed = bool(value)

    def landed_state(state: Any) -> None:
        telemetry.landed_state = getattr(state, "name", str(state))

    topics: list[Topic] = [
        ("position_velocity_ned", t.subscribe_position_velocity_ned(), position_velocity),
        ("flight_mode", t.subscribe_flight_mode(), flight_mode),
        ("armed", t.subscribe_armed(), armed),
        ("landed_state", t.subscribe_landed_state(), landed_state),
        ("position", t.subscribe_position(), position),
        ("odometry", t.subscribe_odometry(), odometry),
    ]
    if correction is not None:
        topics.append(("gps_info", t.subscribe_gps_info(), gps_info))
        topics.append(("raw_gps", t.subscribe_raw_gps(), raw_gps))
    if subscribe_attitude:
        topics.append(("attitude_euler", t.subscribe_attitude_euler(), attitude))
    for message in autopilot.messages:
        stream = direct.subscribe_message(message)
        store = message_observer(autopilot, system_id, message, telemetry)
        topics.append((message, stream, store))
    return topics
