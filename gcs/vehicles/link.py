"""The MAVSDK vehicle session: telemetry, arming, takeoff, offboard, hold, land.

One `VehicleLink` per vehicle (a `gcs.vehicles.session.VehicleSession`), made by
`gcs.vehicles.sessions.MavsdkSessions`.
It connects through `mavsdk.asyncio` (`Mavsdk`, `first_autopilot`, `ActionAsync`, `OffboardAsync`,
`TelemetryAsync`) and follows its telemetry with MAVSDK's `async for` subscriptions, one task
per topic that stores the latest sample. Its setpoints go through
`gcs.vehicles.offboard_stream.OffboardStream` (the hot path, and their release).

Each link owns its telemetry tasks and cancels them in `stop()`; every state change goes through
`set_state` and is logged. Whether a vehicle is lost or in its failsafe is decided by the
station (`gcs.station.fleet_health`), not here.
"""

from __future__ import annotations

import asyncio
import logging
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

from gcs.estimation.gps_correction import GpsCorrection
from gcs.exceptions import VehicleCommandError, VehicleConnectionError
from gcs.vehicles.autopilots import Autopilot, wait_ready
from gcs.vehicles.autopilots.base import GPS_RAW_INT, MAV_CMD_SET_MESSAGE_INTERVAL
from gcs.vehicles.autopilots.braking import FailsafeBraking
from gcs.vehicles.autopilots.mavsdk_channel import (
    fetch_message,
    learn_autopilot,
    read_param,
    send_command,
    send_gcs_heartbeat,
    send_message,
    send_message_now,
    write_param,
)
from gcs.vehicles.mavsdk_hub import MavsdkHub, route_mavsdk_logs
from gcs.vehicles.offboard_stream import OffboardStream
from gcs.vehicles.session import FLOWN_STATES, LinkState, Telemetry
from gcs.vehicles.takeoff import wait_airborne
from gcs.vehicles.telemetry_topics import follow, telemetry_topics

__all__ = ["LinkState", "Telemetry", "VehicleLink"]

logger = logging.getLogger(__name__)

CONNECT_TIMEOUT = 15.0
"""[s] Time to wait for a vehicle's first heartbeat."""
COMMAND_TIMEOUT = 5.0
"""[s] Time to wait for a command (arm, offboard start, hold, land) to be acknowledged."""
TAKEOFF_TIMEOUT = 30.0
"""[s] Time to wait for a takeoff to reach its altitude."""
TELEMETRY_RATE = 50.0
"""[Hz] Rate asked of the vehicle for position + velocity."""
GPS_RATE = 10.0
"""[Hz] GPS_RAW_INT asked of any autopilot where the station corrects positions to it, and only
there (PX4 SIH's GPS updates at 8 Hz, ArduPilot SITL's at 5 Hz; neither sends faster)."""
STATION_SYSTEM_ID = 245
"""MAVSDK's system id as a ground station (`Configuration` for GROUND_STATION)."""
READY_TIMEOUT = 90.0
"""[s] Time to wait, after the heartbeat, for a position estimate (ArduCopter: ~40 s for GPS)."""


class VehicleLink:
    """One vehicle over MAVSDK.

    Args:
        index: The vehicle's index in the fleet (for logs and errors).
        url: MAVSDK connection URL, e.g. "udpin://127.0.0.1:14540".
        system_id: Expected MAVLink system id (checked; None accepts any).
        connect_timeout: Time [s] to wait for its first heartbeat.
        clock: Monotonic clock [s] used for every timestamp.
        hub: A shared MAVSDK instance (then `system_id` is required); None: one of its own.
        subscribe_attitude: Also follow the attitude (50 Hz more samples per vehicle; the
            station does not need it: it commands yaw 0 and reads position and velocity).
        follow_global: The station flies it in a geodetic fleet frame: ask for its global
            position at `TELEMETRY_RATE` and wait for the first one on connecting.
        gps: It flies with GPS (fleet file `gps`); its adapter picks its modes by it.
        hover_thrust: Its configured hover thrust (normalised), for the adapter's checks.
        ready_timeout: Time [s] to wait, after the heartbeat, for a position estimate.

    The autopilot adapter (`gcs.vehicles.autopilots`) is chosen from the heartbeat on connecting;
    the link implements its `AutopilotChannel` (`command`, `mavsdk`, `get_param`, `set_param`).
        gps_correction: Follow the raw GPS too and hold the global position to it on
            average (`telemetry.gps_correction`).
    """

    def __init__(
        self,
        index: int,
        url: str,
        system_id: int | None = None,
        *,
        connect_timeout: float = CONNECT_TIMEOUT,
        clock: Callable[[], float] = time.monotonic,
        hub: MavsdkHub | None = None,
        subscribe_attitude: bool = False,
        follow_global: bool = False,
        gps: bool = True,
        hover_thrust: float = 0.5,
        ready_timeout: float = READY_TIMEOUT,
        gps_correction: GpsCorrection | None = None,
    ) -> None:
        if hub is not None and system_id is None:
            raise ValueError(f"vehicle {index}: a shared MAVSDK hub needs the system id")
        self.subscribe_attitude = subscribe_attitude
        self.follow_global = follow_global
        self.gps_correction = gps_correction
        self.hub = hub
        self.index = index
        self.url = url
        self.system_id = system_id
        self.connect_timeout = connect_timeout
        self.clock = clock
        self.telemetry = Telemetry()
        self.state = LinkState.IDLE
        self.setpoints_sent = 0
        self._sdk: Any = None
        self._action: Any = None
        self._stream = OffboardStream(index)
        self._telemetry_async: Any = None
        self.gps = gps
        self.hover_thrust = hover_thrust
        self.ready_timeout = ready_timeout
        self.autopilot = Autopilot(gps, hover_thrust)  # until the heartbeat names it
        self._direct: Any = None  # MavlinkDirectAsync: explicit commands, adapter messages
        self._param: Any = None
        self._tasks: list[asyncio.Task[None]] = []
        self._system: Any = None
        self.station_system_id = (
            hub.station_system_id if hub is not None and hub.station_system_id is not None
            else STATION_SYSTEM_ID
        )  # fmt: skip
        self._last_heartbeat = -math.inf
        self.on_state: Callable[[LinkState, str], None] | None = None
        """Called after every state change (the streamer process reports them)."""

    def __repr__(self) -> str:
        return f"VehicleLink({self.index}, {self.url!r}, state={self.state.value})"

    @property
    def braking(self) -> FailsafeBraking | None:
        """Its own failsafe's braking envelope (its adapter's, known once connected)."""
        return self.autopilot.braking

    @property
    def loss_timeout(self) -> float | None:
        """[s] Its own failsafe's offboard-loss timeout (its adapter's, read once connected)."""
        return self.autopilot.loss_timeout

    def set_state(self, state: LinkState, reason: str = "") -> None:
        if state is self.state:
            return
        logger.info("vehicle %d: %s -> %s%s", self.index, self.state.value, state.value,
                    f" ({reason})" if reason else "")
        self.state = state
        if self.on_state is not None:
            self.on_state(state, reason)

    # --- connection --------------------------------------------------------------------------

    async def connect(self) -> None:
        """Open the MAVSDK connection, wait for the autopilot, follow its telemetry.

        Raises:
            VehicleConnectionError: no autopilot within `connect_timeout`.
            VehicleCommandError: the autopilot has a different system id than configured.
        """
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.asyncio.plugins.param import ParamAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        route_mavsdk_logs()
        self.set_state(LinkState.CONNECTING, self.url)
        try:
            if self.hub is not None and self.system_id is not None:
                system = await self.hub.system(self.url, self.system_id, self.connect_timeout)
            else:
                config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
                self._sdk = Mavsdk(config)
                await self._sdk.add_any_connection(self.url)
                system = await self._sdk.first_autopilot(timeout_s=self.connect_timeout)
        except Exception as e:  # MavsdkConnectionError names no vehicle: this does
            self.set_state(LinkState.STOPPED, "connection not opened")
            raise VehicleCommandError(
                self.index, "connect", f"{e}; check the URL {self.url!r} in the fleet file"
            ) from e
        if system is None:
            self.set_state(LinkState.STOPPED, "no heartbeat")
            raise VehicleConnectionError(self.index, self.url, self.connect_timeout)
        sysid = await system.get_system_id()
        if self.system_id is not None and sysid != self.system_id:
            self.set_state(LinkState.STOPPED, "wrong system id")
            raise VehicleCommandError(
                self.index,
                "connect",
                f"autopilot on {self.url} has system id {sysid}, configured {self.system_id}",
            )
        self.system_id = sysid
        self._system = system
        # no other plugin and no command before the heartbeat that names the autopilot (MAVSDK
        # fills unused command parameters with NaN until then)
        self._direct = MavlinkDirectAsync(system)
        try:
            self.autopilot = await learn_autopilot(
                self._direct, system, sysid, self.index, self.gps, self.hover_thrust,
                self.telemetry, self.connect_timeout,
            )  # fmt: skip
        except TimeoutError as e:
            self.set_state(LinkState.STOPPED, "no heartbeat naming the autopilot")
            raise VehicleConnectionError(self.index, self.url, self.connect_timeout) from e
        self._action = ActionAsync(system)
        self._stream.open(system)
        self._telemetry_async = TelemetryAsync(system)
        self._param = ParamAsync(system)
        self._follow_telemetry()
        intervals = self.autopilot.telemetry_intervals(
            self.follow_global, self.subscribe_attitude, TELEMETRY_RATE
        )
        if self.gps_correction is not None:
            intervals.append((GPS_RAW_INT, GPS_RATE))
        for message, rate in intervals:
            try:
                await self.command(
                    "set message interval", MAV_CMD_SET_MESSAGE_INTERVAL, (message, 1e6 / rate)
                )
            except VehicleCommandError as e:  # the vehicle may not honour SET_MESSAGE_INTERVAL
                logger.warning("vehicle %d: could not set the telemetry rate: %s", self.index, e)
        await self.autopilot.configure(self)
        await wait_ready(
            self.index, self.autopilot, self.telemetry, self.follow_global, self.ready_timeout,
            self.clock,
        )  # fmt: skip
        self.set_state(LinkState.CONNECTED, f"system id {sysid}, {self.autopilot.name}")

    def _follow_telemetry(self) -> None:
        """One task per telemetry topic, each storing the latest sample."""
        assert self.system_id is not None  # known once connected
        self._tasks += follow(telemetry_topics(
            self._telemetry_async, self._direct, self.autopilot, self.system_id,
            self.telemetry, self.clock, self.gps_correction, self.subscribe_attitude,
        ), self.index)  # fmt: skip

    # --- commands ----------------------------------------------------------------------------

    async def _command(self, name: str, coro: Any, timeout: float = COMMAND_TIMEOUT) -> None:
        try:
            await asyncio.wait_for(coro, timeout)
        except TimeoutError as e:
            raise VehicleCommandError(self.index, name, f"no answer within {timeout:g} s") from e
        except Exception as e:
            raise VehicleCommandError(self.index, name, str(e)) from e

    async def command(self, name: str, command: int, params: Sequence[float]) -> None:
        """COMMAND_LONG with all 7 `params` (never NaN), acknowledged (`AutopilotChannel`)."""
        assert self.system_id is not None
        await send_command(self._direct, self.system_id, self.index, name, command, params)

    async def mavsdk(self, action: str) -> None:
        """Run MAVSDK's own `action` (`gcs.vehicles.autopilots.base.MAVSDK_ACTIONS`)."""
        calls = {
            "arm": lambda: self._action.arm(),
            "takeoff": lambda: self._action.takeoff(),
            "hold": lambda: self._action.hold(),
            "land": lambda: self._action.land(),
            "offboard start": lambda: self._stream.plugin.start(),
            "offboard stop": lambda: self._stream.plugin.stop(),
        }
        await self._command(action, calls[action]())

    async def send_message(self, message: str, fields: dict[str, Any]) -> None:
        assert self.system_id is not None
        await send_message(self._direct, self.system_id, self.index, message, fields)

    async def fetch_message(self, message: str, message_id: int, timeout: float) -> dict[str, Any]:
        assert self.system_id is not None
        return await fetch_message(
            self._direct, self.system_id, self.index, message, message_id, timeout, self.command
        )

    def send_now(self, message: str, fields: dict[str, Any]) -> None:
        if self._direct is not None and self.system_id is not None:
            send_message_now(self._direct, self.system_id, self.index, message, fields)

    async def get_param(self, name: str, integer: bool = True) -> float:
        return await read_param(self._param, self.index, name, integer)

    async def set_param(self, name: str, value: float, integer: bool = True) -> None:
        await write_param(self._param, self.index, name, value, integer)

    async def arm(self) -> None:
        self.set_state(LinkState.ARMING)
        await self.autopilot.arm(self)

    async def takeoff(self, altitude: float, timeout: float = TAKEOFF_TIMEOUT) -> None:
        """Take off to `altitude` [m] above the vehicle's home and wait until it is there
        (PX4: MAVSDK's takeoff, then `gcs.vehicles.takeoff.wait_airborne`; ArduPilot: its
        adapter's NAV_TAKEOFF in GUIDED).

        Raises:
            VehicleCommandError: refused, or not there within `timeout` [s]: the message says
                what was seen (mode, landed state, height above home, vertical speed).
        """
        self.set_state(LinkState.TAKING_OFF, f"to {altitude:.2f} m above home")
        if self.autopilot.takes_off_itself:  # ArduPilot: NAV_TAKEOFF in GUIDED
            await self.autopilot.takeoff(self, altitude, timeout)
            self.set_state(LinkState.CONNECTED, "airborne")
            return
        z_home = float(self.telemetry.position_ned[2])
        await self._command("set takeoff altitude", self._action.set_takeoff_altitude(altitude))
        await self._command("takeoff", self._action.takeoff())

        async def ask_again() -> None:
            await self._command("arm", self._action.arm())
            await self._command("takeoff", self._action.takeoff())

        height, mode = await wait_airborne(
            self.index, self.telemetry, self.clock, z_home, altitude, timeout, ask_again
        )
        logger.info("vehicle %d: airborne, %.2f m above home (%s)", self.index, height, mode)
        self.set_state(LinkState.CONNECTED, "airborne")

    def send_attitude(self, roll: float, pitch: float, yaw: float, thrust: float) -> bool:
        """Send one attitude + thrust setpoint; angles in [rad], thrust normalised 0..1.

        Returns False (and sends nothing) when the link is not streaming or offboard.
        """
        if self.state not in FLOWN_STATES or not self._stream.is_open:
            return False
        if self.state is LinkState.CONNECTED:
            self.set_state(LinkState.STREAMING)
        if not self._stream.send(roll, pitch, yaw, self.autopilot.thrust(thrust)):
            return False
        self.setpoints_sent += 1
        return True

    def keepalive(self, now: float) -> None:
        """The streamer's tick: a GCS heartbeat when the adapter wants more than MAVSDK's
        (`Autopilot.heartbeat_period`), from the streamer's loop, so that they stop when it
        stops."""
        period = self.autopilot.heartbeat_period
        if period is None or now - self._last_heartbeat < period or self.system_id is None:
            return
        if self._direct is None or self.state in (LinkState.STOPPED, LinkState.IDLE):
            return
        self._last_heartbeat = now
        send_gcs_heartbeat(self._direct, self.system_id, self.index)

    async def start_offboard(self) -> None:
        """Switch to offboard; the setpoint stream must already be running."""
        if self.state is not LinkState.STREAMING:
            raise VehicleCommandError(
                self.index, "offboard start", f"stream setpoints first (state {self.state.value})"
            )
        await self.autopilot.start_offboard(self)
        self.set_state(LinkState.OFFBOARD)

    def release(self, reason: str) -> None:
        """Stop every setpoint to this vehicle without commanding it a mode (for a vehicle
        lost or in its failsafe the stale setpoint MAVSDK re-sends must stop too; see
        `OffboardStream.release`). Safe to call from another thread (the loop watchdog's)."""
        if not self._stream.release(reason):
            return
        logger.info("vehicle %d: setpoints stopped (%s)", self.index, reason)
        self.autopilot.released(self, reason)  # ArduPilot: BRAKE, it has no failsafe for this

    async def resume(self) -> None:
        """After a release (a failsafe the station caused): a new offboard plugin, so that the
        setpoint stream can start again; state CONNECTED (streaming next, then
        `start_offboard`)."""
        if self._system is None:
            raise VehicleCommandError(self.index, "resume", "not connected")
        self._stream.reopen(self._system)
        self.autopilot.resumed()
        self.set_state(LinkState.CONNECTED, "resumed after a failsafe the station caused")

    def end(self) -> None:
        """Stop the setpoint stream for the end of the flight; a mode change after this is
        expected (no failsafe report)."""
        if self.state in FLOWN_STATES:
            self.set_state(LinkState.ENDING)

    async def hold(self) -> None:
        """End offboard and hold position."""
        if self.state in (LinkState.LOST, LinkState.STOPPED, LinkState.FAILSAFE):
            return
        streaming = self.state in (LinkState.OFFBOARD, LinkState.STREAMING, LinkState.ENDING)
        await self.autopilot.hold(self, streaming and self._stream.is_open)
        self.set_state(LinkState.HOLD)

    async def land(self) -> None:
        if self.state in (LinkState.LOST, LinkState.STOPPED, LinkState.FAILSAFE):
            return
        await self.autopilot.land(self)
        self.set_state(LinkState.LANDING)

    async def stop(self) -> None:
        """Cancel the telemetry tasks and close the MAVSDK plugins and instance."""
        for task in self._tasks:
            task.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        self._tasks.clear()
        # Plugins before the instance: an offboard plugin left to the garbage collector after
        # its Mavsdk was destroyed corrupts the heap at exit (seen with 24 vehicles).
        self._stream.close()
        for plugin in (self._action, self._telemetry_async, self._direct, self._param):
            if plugin is not None:
                try:
                    plugin.destroy()  # idempotent
                except Exception as e:
                    logger.debug("vehicle %d: plugin destroy: %s", self.index, e)
        if self._sdk is not None:
            sdk, self._sdk = self._sdk, None
            sdk.destroy()
        self.set_state(LinkState.STOPPED)
