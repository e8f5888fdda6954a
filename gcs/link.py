"""The link to one vehicle through MAVSDK: telemetry, arming, takeoff, offboard, hold, land.

One `VehicleLink` per vehicle. It connects through `mavsdk.asyncio` (`Mavsdk`,
`first_autopilot`, `ActionAsync`, `OffboardAsync`, `TelemetryAsync`). Two hot paths bypass the
asyncio wrappers and use the ctypes plugin each wrapper already holds (`wrapper._plugin`):

- telemetry: MAVSDK calls our callbacks on its own thread; they store the latest sample (a
  single attribute assignment, atomic under the GIL) instead of waking the event loop for each
  message, which with 24 vehicles x 50 Hz x several topics would be thousands of thread hops a
  second on a 2-core machine;
- `send_attitude`: `Offboard.set_attitude` only queues a MAVLink message, so it is called
  directly from the 50 Hz setpoint task rather than through a thread-pool executor.

Each link owns one watchdog task (lost detection, mode changes) and cancels it in `stop()`;
every state change goes through `_set_state` and is logged.
"""

from __future__ import annotations

import asyncio
import enum
import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from gcs.exceptions import VehicleCommandError, VehicleConnectionError

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

LOST_TIMEOUT = 1.5
"""[s] Telemetry silence after which a vehicle is lost."""
CONNECT_TIMEOUT = 15.0
"""[s] Time to wait for a vehicle's first heartbeat."""
COMMAND_TIMEOUT = 5.0
"""[s] Time to wait for a command (arm, offboard start, hold, land) to be acknowledged."""
TAKEOFF_TIMEOUT = 30.0
"""[s] Time to wait for a takeoff to reach its altitude."""
WATCHDOG_PERIOD = 0.05
"""[s] Period of the lost / mode watchdog."""
TELEMETRY_RATE = 50.0
"""[Hz] Rate asked of the vehicle for position + velocity."""


OFFBOARD_CONFIRM_TIMEOUT = 3.0
"""[s] After offboard start, the vehicle must report OFFBOARD within this (else: failsafe)."""

_mavsdk_logs_routed = False


def route_mavsdk_logs() -> None:
    """Send MAVSDK's own log lines (printed to stdout by default) to the "mavsdk" logger."""
    global _mavsdk_logs_routed
    if _mavsdk_logs_routed:
        return
    from mavsdk import LogLevel, log_subscribe

    mavsdk_logger = logging.getLogger("mavsdk")
    levels = {
        LogLevel.DEBUG: logging.DEBUG,
        LogLevel.INFO: logging.INFO,
        LogLevel.WARN: logging.WARNING,
        LogLevel.ERROR: logging.ERROR,
    }

    def handler(level: Any, message: str, file: str | None, line: int) -> bool:
        mavsdk_logger.log(levels.get(level, logging.INFO), "%s", message)
        return True  # handled: do not print

    log_subscribe(handler)
    _mavsdk_logs_routed = True


class LinkState(enum.Enum):
    """Where a vehicle link stands."""

    IDLE = "idle"
    CONNECTING = "connecting"
    CONNECTED = "connected"
    ARMING = "arming"
    TAKING_OFF = "taking off"
    STREAMING = "streaming"  # setpoints flowing, offboard not yet entered
    OFFBOARD = "offboard"
    FAILSAFE = "failsafe"  # left offboard on its own: not fought
    ENDING = "ending"  # the station is ending the flight: no more setpoints, hold/land next
    HOLD = "hold"  # commanded by us at the end
    LANDING = "landing"
    LOST = "lost"
    STOPPED = "stopped"


@dataclass
class Telemetry:
    """The latest telemetry of one vehicle (local NED, as MAVLink reports it).

    Attributes:
        position_ned: [m], NaN until the first sample.
        velocity_ned: [m/s].
        position_time: Clock time of the last position sample [s].
        roll, pitch, yaw: [rad], NaN until the first sample (only with subscribe_attitude).
        flight_mode: MAVSDK FlightMode name, e.g. "OFFBOARD", "HOLD".
        armed: Armed flag.
        landed_state: MAVSDK LandedState name, e.g. "IN_AIR", "ON_GROUND".
        last_update: Clock time of the last telemetry of any kind [s].
        samples: Number of position samples received.
    """

    position_ned: Array = field(default_factory=lambda: np.full(3, np.nan))
    velocity_ned: Array = field(default_factory=lambda: np.full(3, np.nan))
    position_time: float = -math.inf
    roll: float = math.nan
    pitch: float = math.nan
    yaw: float = math.nan
    flight_mode: str = "UNKNOWN"
    armed: bool = False
    landed_state: str = "UNKNOWN"
    last_update: float = -math.inf
    samples: int = 0


class MavsdkHub:
    """One MAVSDK instance shared by several links, systems told apart by system id.

    Measured on this 2-core machine with 24 simulated vehicles streaming telemetry: one shared
    instance costs 0.28 of a core (simulator included), one instance per vehicle 0.43, each
    instance running its own I/O and callback threads. The station uses a hub by default.
    """

    def __init__(self) -> None:
        self._sdk: Any = None
        self._urls: set[str] = set()

    async def _instance(self) -> Any:
        if self._sdk is None:
            from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

            route_mavsdk_logs()
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            self._sdk = Mavsdk(config)
        return self._sdk

    async def system(self, url: str, system_id: int, timeout: float) -> Any:
        """The autopilot with `system_id` on `url` (connected once per URL), or None."""
        sdk = await self._instance()
        if url not in self._urls:
            await sdk.add_any_connection(url)
            self._urls.add(url)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for system in await sdk.get_systems():
                if await system.get_system_id() == system_id and await system.has_autopilot():
                    return system
            await asyncio.sleep(0.1)
        return None

    def close(self) -> None:
        """Destroy the instance (after every link using it has stopped)."""
        if self._sdk is not None:
            sdk, self._sdk = self._sdk, None
            sdk.destroy()
        self._urls.clear()


class VehicleLink:
    """One vehicle over MAVSDK.

    Args:
        index: The vehicle's index in the fleet (for logs and errors).
        url: MAVSDK connection URL, e.g. "udpin://127.0.0.1:14540".
        system_id: Expected MAVLink system id (checked; None accepts any).
        lost_timeout: Telemetry silence [s] after which the vehicle is lost.
        connect_timeout: Time [s] to wait for its first heartbeat.
        clock: Monotonic clock [s] used for every timestamp.
        on_lost: Called once (on the event loop) when the vehicle is declared lost.
        on_failsafe: Called once when it leaves offboard without being asked to.
        hub: A shared MAVSDK instance (then `system_id` is required); None: one of its own.
        subscribe_attitude: Also follow the attitude (50 Hz more callbacks per vehicle; the
            station does not need it: it commands yaw 0 and reads position and velocity).
    """

    def __init__(
        self,
        index: int,
        url: str,
        system_id: int | None = None,
        *,
        lost_timeout: float = LOST_TIMEOUT,
        connect_timeout: float = CONNECT_TIMEOUT,
        clock: Callable[[], float] = time.monotonic,
        on_lost: Callable[[VehicleLink], None] | None = None,
        on_failsafe: Callable[[VehicleLink, str], None] | None = None,
        hub: MavsdkHub | None = None,
        subscribe_attitude: bool = False,
    ) -> None:
        self.subscribe_attitude = subscribe_attitude
        if hub is not None and system_id is None:
            raise ValueError(f"vehicle {index}: a shared MAVSDK hub needs the system id")
        self.hub = hub
        self.index = index
        self.url = url
        self.system_id = system_id
        self.lost_timeout = lost_timeout
        self.connect_timeout = connect_timeout
        self.clock = clock
        self.on_lost = on_lost
        self.on_failsafe = on_failsafe
        self.telemetry = Telemetry()
        self.state = LinkState.IDLE
        self.setpoints_sent = 0
        self.lost_at: float | None = None
        self._sdk: Any = None
        self._system: Any = None
        self._action: Any = None
        self._offboard: Any = None
        self._offboard_sync: Any = None
        self._telemetry_async: Any = None
        self._telemetry_sync: Any = None
        self._attitude_type: Any = None
        self._subscriptions: list[tuple[Callable[[Any], None], Any]] = []
        self._watchdog: asyncio.Task[None] | None = None
        self._offboard_since = math.inf
        self._offboard_confirmed = False

    def __repr__(self) -> str:
        return f"VehicleLink({self.index}, {self.url!r}, state={self.state.value})"

    # --- state -------------------------------------------------------------------------------

    def _set_state(self, state: LinkState, reason: str = "") -> None:
        if state is self.state:
            return
        logger.info(
            "vehicle %d: %s -> %s%s",
            self.index,
            self.state.value,
            state.value,
            f" ({reason})" if reason else "",
        )
        self.state = state

    @property
    def flying_offboard(self) -> bool:
        return self.state is LinkState.OFFBOARD

    @property
    def usable(self) -> bool:
        """True while the station may fly this vehicle."""
        return self.state in (LinkState.CONNECTED, LinkState.STREAMING, LinkState.OFFBOARD)

    def silence(self, now: float | None = None) -> float:
        """Time since the last telemetry of any kind [s]."""
        return (self.clock() if now is None else now) - self.telemetry.last_update

    # --- connection --------------------------------------------------------------------------

    async def connect(self) -> None:
        """Open the MAVSDK connection, wait for the autopilot, start telemetry and the watchdog.

        Raises:
            VehicleConnectionError: no autopilot within `connect_timeout`.
            VehicleCommandError: the autopilot has a different system id than configured.
        """
        from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.offboard import Attitude, OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        route_mavsdk_logs()
        self._set_state(LinkState.CONNECTING, self.url)
        if self.hub is not None and self.system_id is not None:
            system = await self.hub.system(self.url, self.system_id, self.connect_timeout)
        else:
            config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            self._sdk = Mavsdk(config)
            await self._sdk.add_any_connection(self.url)
            system = await self._sdk.first_autopilot(timeout_s=self.connect_timeout)
        if system is None:
            self._set_state(LinkState.STOPPED, "no heartbeat")
            raise VehicleConnectionError(self.index, self.url, self.connect_timeout)
        sysid = await system.get_system_id()
        if self.system_id is not None and sysid != self.system_id:
            self._set_state(LinkState.STOPPED, "wrong system id")
            raise VehicleCommandError(
                self.index,
                "connect",
                f"autopilot on {self.url} has system id {sysid}, configured {self.system_id}",
            )
        self.system_id = sysid
        self._system = system
        self._action = ActionAsync(system)
        self._offboard = OffboardAsync(system)
        self._offboard_sync = self._offboard._plugin
        self._telemetry_async = TelemetryAsync(system)
        self._telemetry_sync = self._telemetry_async._plugin
        self._attitude_type = Attitude
        self._subscribe()
        try:
            await asyncio.wait_for(
                self._telemetry_async.set_rate_position_velocity_ned(TELEMETRY_RATE),
                COMMAND_TIMEOUT,
            )
        except Exception as e:  # the vehicle may not honour SET_MESSAGE_INTERVAL
            logger.warning("vehicle %d: could not set the telemetry rate: %s", self.index, e)
        await self.wait_for_position(self.connect_timeout)
        await self.wait_for_heartbeat(self.connect_timeout)
        self._set_state(LinkState.CONNECTED, f"system id {sysid}")
        self._watchdog = asyncio.create_task(self._watch(), name=f"link{self.index}-watchdog")

    def _subscribe(self) -> None:
        t = self._telemetry_sync
        telemetry = self.telemetry
        clock = self.clock

        def on_position_velocity(data: Any, _user: Any) -> None:
            p, v = data.position, data.velocity
            now = clock()
            telemetry.position_ned = np.array([p.north_m, p.east_m, p.down_m])
            telemetry.velocity_ned = np.array([v.north_m_s, v.east_m_s, v.down_m_s])
            telemetry.position_time = now
            telemetry.last_update = now
            telemetry.samples += 1

        def on_attitude(data: Any, _user: Any) -> None:
            telemetry.roll = math.radians(data.roll_deg)
            telemetry.pitch = math.radians(data.pitch_deg)
            telemetry.yaw = math.radians(data.yaw_deg)
            telemetry.last_update = clock()

        def on_flight_mode(mode: Any, _user: Any) -> None:
            telemetry.flight_mode = getattr(mode, "name", str(mode))

        def on_armed(armed: Any, _user: Any) -> None:
            telemetry.armed = bool(armed)

        def on_landed(state: Any, _user: Any) -> None:
            telemetry.landed_state = getattr(state, "name", str(state))

        topics: list[tuple[str, Callable[[Any, Any], None]]] = [
            ("position_velocity_ned", on_position_velocity),
            ("flight_mode", on_flight_mode),
            ("armed", on_armed),
            ("landed_state", on_landed),
        ]
        if self.subscribe_attitude:
            topics.append(("attitude_euler", on_attitude))
        for name, callback in topics:
            handle = getattr(t, "subscribe_" + name)(callback)
            self._subscriptions.append((getattr(t, "unsubscribe_" + name), handle))

    async def wait_for_position(self, timeout: float) -> None:
        """Wait until a position sample arrived (bounded by `timeout` [s])."""
        deadline = self.clock() + timeout
        while self.telemetry.samples == 0:
            if self.clock() > deadline:
                raise VehicleConnectionError(self.index, self.url, timeout)
            await asyncio.sleep(0.02)

    async def wait_for_heartbeat(self, timeout: float) -> None:
        """Wait until the flight mode (from a heartbeat) is known (bounded by `timeout` [s])."""
        deadline = self.clock() + timeout
        while self.telemetry.flight_mode == "UNKNOWN":
            if self.clock() > deadline:
                raise VehicleConnectionError(self.index, self.url, timeout)
            await asyncio.sleep(0.02)

    async def _watch(self) -> None:
        """Declare the vehicle lost after `lost_timeout` of silence; notice failsafes."""
        while True:
            await asyncio.sleep(WATCHDOG_PERIOD)
            now = self.clock()
            if self.state is LinkState.LOST:
                if self.silence(now) < self.lost_timeout:
                    logger.warning(
                        "vehicle %d: telemetry is back after %.1f s; it stays out of the fleet",
                        self.index,
                        now - (self.lost_at or now),
                    )
                continue
            if self.state in (LinkState.STOPPED,):
                return
            if self.silence(now) > self.lost_timeout:
                self.lost_at = now
                self._set_state(LinkState.LOST, f"no telemetry for {self.silence(now):.2f} s")
                if self.on_lost is not None:
                    self.on_lost(self)
                continue
            if self.state is not LinkState.OFFBOARD:
                continue
            mode = self.telemetry.flight_mode
            if mode == "OFFBOARD":
                self._offboard_confirmed = True
                continue
            # the mode comes with the 1 Hz heartbeat: wait to see OFFBOARD once
            waited = now - self._offboard_since
            if self._offboard_confirmed or waited > OFFBOARD_CONFIRM_TIMEOUT:
                self._set_state(LinkState.FAILSAFE, f"vehicle switched to {mode}")
                if self.on_failsafe is not None:
                    self.on_failsafe(self, mode)

    # --- commands ----------------------------------------------------------------------------

    async def _command(self, name: str, coro: Any, timeout: float = COMMAND_TIMEOUT) -> None:
        try:
            await asyncio.wait_for(coro, timeout)
        except TimeoutError as e:
            raise VehicleCommandError(self.index, name, f"no answer within {timeout:g} s") from e
        except Exception as e:
            raise VehicleCommandError(self.index, name, str(e)) from e

    @property
    def airborne(self) -> bool:
        return self.telemetry.armed and self.telemetry.landed_state not in (
            "ON_GROUND",
            "UNKNOWN",
        )

    async def arm(self) -> None:
        self._set_state(LinkState.ARMING)
        await self._command("arm", self._action.arm())

    async def takeoff(self, altitude: float, timeout: float = TAKEOFF_TIMEOUT) -> None:
        """Take off to `altitude` [m] above the vehicle's home and wait until it is there."""
        self._set_state(LinkState.TAKING_OFF, f"to {altitude:.2f} m")
        await self._command("set takeoff altitude", self._action.set_takeoff_altitude(altitude))
        await self._command("takeoff", self._action.takeoff())
        deadline = self.clock() + timeout
        while True:
            height = -float(self.telemetry.position_ned[2])
            speed = float(np.linalg.norm(self.telemetry.velocity_ned))
            if (
                height >= altitude - 0.15
                and speed < 0.3
                and self.telemetry.flight_mode != "TAKEOFF"
            ):
                break
            if self.clock() > deadline:
                raise VehicleCommandError(
                    self.index, "takeoff", f"at {height:.2f} m after {timeout:g} s"
                )
            await asyncio.sleep(0.1)
        self._set_state(LinkState.CONNECTED, "airborne")

    def send_attitude(self, roll: float, pitch: float, yaw: float, thrust: float) -> bool:
        """Send one attitude + thrust setpoint; angles in [rad], thrust normalised 0..1.

        Returns False (and sends nothing) when the link is not streaming or offboard.
        """
        if self.state not in (LinkState.CONNECTED, LinkState.STREAMING, LinkState.OFFBOARD):
            return False
        if self._offboard_sync is None:
            return False
        if self.state is LinkState.CONNECTED:
            self._set_state(LinkState.STREAMING)
        attitude = self._attitude_type(
            math.degrees(roll), math.degrees(pitch), math.degrees(yaw), float(thrust)
        )
        try:
            self._offboard_sync.set_attitude(attitude)
        except Exception as e:  # a refused setpoint is logged, never fatal
            logger.debug("vehicle %d: setpoint refused: %s", self.index, e)
            return False
        self.setpoints_sent += 1
        return True

    async def start_offboard(self) -> None:
        """Switch to offboard; the setpoint stream must already be running."""
        if self.state is not LinkState.STREAMING:
            raise VehicleCommandError(
                self.index, "offboard start", f"stream setpoints first (state {self.state.value})"
            )
        await self._command("offboard start", self._offboard.start())
        self._offboard_since = self.clock()
        self._offboard_confirmed = self.telemetry.flight_mode == "OFFBOARD"
        self._set_state(LinkState.OFFBOARD)

    def release(self, reason: str) -> None:
        """Stop every setpoint to this vehicle without commanding it a mode.

        MAVSDK keeps re-sending the last setpoint at 20 Hz; for a vehicle that is lost or in
        its failsafe that stale setpoint must stop, but `Offboard.stop` would also ask for
        HOLD, fighting a failsafe that chose LAND or RTL. Destroying the offboard plugin ends
        the re-sending and nothing else; the link sends no setpoint after this.
        """
        plugin, self._offboard_sync = self._offboard_sync, None
        if plugin is None:
            return
        try:
            plugin.destroy()
        except Exception as e:
            logger.debug("vehicle %d: releasing offboard after %s: %s", self.index, reason, e)
        logger.info("vehicle %d: setpoints stopped (%s)", self.index, reason)

    def end(self) -> None:
        """Stop the setpoint stream for the end of the flight; a mode change after this is
        expected (no failsafe report)."""
        if self.state in (LinkState.CONNECTED, LinkState.STREAMING, LinkState.OFFBOARD):
            self._set_state(LinkState.ENDING)

    async def hold(self) -> None:
        """End offboard and hold position."""
        if self.state in (LinkState.LOST, LinkState.STOPPED, LinkState.FAILSAFE):
            return
        if self.state in (LinkState.OFFBOARD, LinkState.STREAMING, LinkState.ENDING):
            await self._command("offboard stop", self._offboard.stop())
        else:
            await self._command("hold", self._action.hold())
        self._set_state(LinkState.HOLD)

    async def land(self) -> None:
        if self.state in (LinkState.LOST, LinkState.STOPPED, LinkState.FAILSAFE):
            return
        await self._command("land", self._action.land())
        self._set_state(LinkState.LANDING)

    async def stop(self) -> None:
        """Cancel the watchdog, unsubscribe and close the MAVSDK instance."""
        if self._watchdog is not None:
            self._watchdog.cancel()
            try:
                await self._watchdog
            except asyncio.CancelledError:
                pass
            self._watchdog = None
        for unsubscribe, handle in self._subscriptions:
            try:
                unsubscribe(handle)
            except Exception as e:
                logger.debug("vehicle %d: unsubscribe: %s", self.index, e)
        self._subscriptions.clear()
        # Plugins before the instance: an offboard plugin left to the garbage collector after
        # its Mavsdk was destroyed corrupts the heap at exit (seen with 24 vehicles).
        for plugin in (self._offboard, self._action, self._telemetry_async):
            if plugin is not None:
                try:
                    plugin.destroy()  # idempotent
                except Exception as e:
                    logger.debug("vehicle %d: plugin destroy: %s", self.index, e)
        self._offboard_sync = None
        if self._sdk is not None:
            sdk, self._sdk = self._sdk, None
            sdk.destroy()
        self._set_state(LinkState.STOPPED)
