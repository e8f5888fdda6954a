"""What differs between autopilots, behind one base (the way skybrush-server keeps
`autopilots/{px4,ardupilot}.py` behind `autopilots/base.py`).

An `Autopilot` is chosen per vehicle from its HEARTBEAT's autopilot field (`gcs.vehicles.autopilots.
autopilot_for`) and drives the vehicle through an `AutopilotChannel`, the few things the MAVSDK
link (`gcs.vehicles.link.VehicleLink`) lends it: explicit COMMAND_LONGs, parameters, MAVSDK's own
actions, and the setpoint stream's release. The base class is the generic behaviour: MAVSDK's
actions (arm, takeoff, offboard, hold, land), PX4's semantics. Each adapter instance belongs to
one vehicle and may keep what it learns from the messages it follows (`messages`, `observe`).
"""

from __future__ import annotations

import asyncio
import logging
import math
from collections.abc import Sequence
from typing import Any, Protocol

from gcs.exceptions import VehicleCommandError
from gcs.vehicles.autopilots.braking import FailsafeBraking
from gcs.vehicles.session import Telemetry

logger = logging.getLogger(__name__)

OFFBOARD_TRIES = 4
OFFBOARD_RETRY = 0.3
"""[s] Between two offboard starts refused for want of a setpoint."""

MAV_CMD_SET_MESSAGE_INTERVAL = 511
LOCAL_POSITION_NED = 32
GLOBAL_POSITION_INT = 33
ATTITUDE = 30
GPS_RAW_INT = 24

MAVSDK_ACTIONS = ("arm", "takeoff", "hold", "land", "offboard start", "offboard stop")
"""The MAVSDK actions a channel runs by name (`AutopilotChannel.mavsdk`)."""


class AutopilotChannel(Protocol):
    """What an adapter may do to its vehicle (implemented by `gcs.vehicles.link.VehicleLink`).

    Attributes:
        index: The vehicle's index in the fleet (for logs and errors).
        telemetry: Its latest telemetry.
        station_system_id: The station's own MAVLink system id on the vehicle's network.
    """

    index: int
    telemetry: Telemetry
    station_system_id: int

    def clock(self) -> float:
        """Monotonic time [s]."""

    async def command(self, name: str, command: int, params: Sequence[float]) -> None:
        """Send COMMAND_LONG `command` with `params` (7 finite floats: never NaN) and wait
        for its acceptance.

        Raises:
            VehicleCommandError: refused or unanswered (`name` in the message).
        """

    async def mavsdk(self, action: str) -> None:
        """Run MAVSDK's own implementation of `action` (one of `MAVSDK_ACTIONS`)."""

    async def send_message(self, message: str, fields: dict[str, Any]) -> None:
        """Send one MAVLink message (by name, its fields; target system/component added)."""

    async def get_param(self, name: str, integer: bool = True) -> float:
        """Read an integer (else float) parameter. Raises VehicleCommandError."""

    async def set_param(self, name: str, value: float, integer: bool = True) -> None:
        """Write an integer (int(value)) or float parameter. Raises VehicleCommandError."""

    def release(self, reason: str) -> None:
        """Stop the setpoint stream (MAVSDK's re-sending included) without a mode command."""

    def send_now(self, message: str, fields: dict[str, Any]) -> None:
        """Send one MAVLink message at once, from any thread (no acknowledgement awaited: the
        station's loop may be stalled); errors are logged."""

    async def fetch_message(self, message: str, message_id: int, timeout: float) -> dict[str, Any]:
        """Ask for one `message` (MAV_CMD_REQUEST_MESSAGE `message_id`) and return its fields
        (a subscription for that one message only: none stays open).

        Raises:
            VehicleCommandError: not answered within `timeout` [s].
        """


def finite_params(name: str, params: Sequence[float]) -> tuple[float, ...]:
    """`params` padded with zeros to the 7 of a COMMAND_LONG; a NaN or inf is refused.

    MAVSDK fills unused parameters with NaN while it does not know the autopilot, and
    ArduPilot SITL dies of a SET_MESSAGE_INTERVAL with NaN in them: every command the station
    sends spells all seven out.

    Raises:
        ValueError: more than 7 parameters, or one not finite.
    """
    values = tuple(float(p) for p in params) + (0.0,) * (7 - len(params))
    if len(values) != 7 or not all(math.isfinite(v) for v in values):
        raise ValueError(f"{name}: COMMAND_LONG takes 7 finite parameters, got {params!r}")
    return values


class Autopilot:
    """Generic MAVLink autopilot: MAVSDK's actions, normalised thrust (as PX4).

    Args:
        gps: The vehicle flies with GPS (fleet file `gps`, default true); without, it needs
            another position source (motion capture) and the adapter's no-GPS modes.
        hover_thrust: The fleet file's hover thrust (normalised), for the adapter's checks.
    """

    name = "generic"
    messages: tuple[str, ...] = ()
    """MAVLink messages the adapter follows (the link hands each to `observe`)."""
    takes_off_itself = False
    """True: the link calls `takeoff`; False: the link's MAVSDK takeoff (PX4's TAKEOFF mode)."""
    names_modes = False
    """True: the adapter sets `telemetry.flight_mode` (from the HEARTBEAT) instead of MAVSDK."""
    heartbeat_period: float | None = None
    """[s] The station's streamer sends the vehicle GCS heartbeats this often besides MAVSDK's
    1 Hz ones (None: only MAVSDK's), for a failsafe that watches them (ArduCopter's)."""

    def __init__(self, gps: bool = True, hover_thrust: float = 0.5) -> None:
        self.gps = gps
        self.hover_thrust = hover_thrust
        self.braking: FailsafeBraking | None = None
        """What its own failsafe flies when setpoints stop (None: unknown)."""
        self.loss_timeout: float | None = None
        """[s] The silence after which its own failsafe takes it out of offboard, as read
        back from the vehicle (None: unknown)."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}(gps={self.gps})"

    def telemetry_intervals(
        self, follow_global: bool, attitude: bool, rate: float
    ) -> list[tuple[int, float]]:
        """(MAVLink message id, rate [Hz]) the station asks for with SET_MESSAGE_INTERVAL."""
        wanted = [(LOCAL_POSITION_NED, rate)]
        if follow_global:
            wanted.append((GLOBAL_POSITION_INT, rate))
        if attitude:
            wanted.append((ATTITUDE, rate))
        return wanted

    def observe(self, message: str, fields: dict[str, Any], telemetry: Telemetry) -> None:
        """One of `messages` arrived (its fields as MAVSDK's MavlinkDirect decodes them)."""

    def missing(self, telemetry: Telemetry, follow_global: bool) -> str | None:
        """What the vehicle lacks to be flown (None: ready), in words for the logs."""
        if telemetry.samples == 0:
            return "no position estimate yet (no LOCAL_POSITION_NED)"
        if follow_global and not math.isfinite(telemetry.global_position[0]):
            return "no global position yet (no GLOBAL_POSITION_INT)"
        if telemetry.flight_mode == "UNKNOWN":
            return "no flight mode yet"
        return None

    async def configure(self, channel: AutopilotChannel) -> None:
        """Set (and verify) what the station needs of the vehicle before it flies.

        The generic adapter knows nothing of the vehicle's own failsafe: no braking envelope
        (`braking` None), said once, loudly: the planner cannot keep what that failsafe
        flies clear of the others."""
        logger.warning(
            "vehicle %d (%s): no braking envelope is known for this autopilot: what its own "
            "failsafe flies when setpoints stop is outside the planner's certificate",
            channel.index, self.name,
        )  # fmt: skip

    async def arm(self, channel: AutopilotChannel) -> None:
        await channel.mavsdk("arm")

    async def takeoff(self, channel: AutopilotChannel, altitude: float, timeout: float) -> None:
        """Take off to `altitude` [m] above home and return once there (`takes_off_itself`)."""
        raise NotImplementedError

    async def start_offboard(self, channel: AutopilotChannel) -> None:
        """Offboard, asked again while MAVSDK says it holds no setpoint yet (the stream is
        running: five companions on two cores saw NO_SETPOINT_SET 4 s after it began)."""
        for attempt in range(OFFBOARD_TRIES):
            try:
                await channel.mavsdk("offboard start")
                return
            except VehicleCommandError as e:
                if "NO_SETPOINT_SET" not in e.reason or attempt == OFFBOARD_TRIES - 1:
                    raise
                logger.warning("vehicle %d: offboard start refused (%s): again in %.1f s",
                               channel.index, e.reason, OFFBOARD_RETRY)
                await asyncio.sleep(OFFBOARD_RETRY)

    async def hold(self, channel: AutopilotChannel, streaming: bool) -> None:
        """Hold position; `streaming`: setpoints are still being sent (offboard to end)."""
        await channel.mavsdk("offboard stop" if streaming else "hold")

    async def land(self, channel: AutopilotChannel) -> None:
        await channel.mavsdk("land")

    def released(self, channel: AutopilotChannel, reason: str) -> None:
        """The setpoint stream was released (`channel.release`), possibly from the loop
        watchdog's thread while the loop is stalled: nothing to do for an autopilot whose own
        offboard-loss failsafe takes over (PX4)."""

    def resumed(self) -> None:
        """The station takes the vehicle back after a failsafe it caused (`link.resume`)."""

    def thrust(self, thrust: float) -> float:
        """The attitude target's thrust field for a normalised thrust (0..1)."""
        return thrust

