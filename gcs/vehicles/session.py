"""What the station needs of one vehicle: a session (telemetry, commands, the setpoint stream).

`gcs.vehicles.link.VehicleLink` is the MAVSDK session; tests hand the station in-memory ones through
a `SessionFactory`. The station decides when a vehicle is lost or in its failsafe (one fleet-wide
health task, `gcs.station.fleet_health`); a session only reports what the vehicle says and carries
out commands.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

import numpy as np
import numpy.typing as npt

from gcs.config.vehicles import VehicleConfig

if TYPE_CHECKING:  # the adapters import this module
    from gcs.vehicles.autopilots.braking import FailsafeBraking

Array = npt.NDArray[np.float64]


class LinkState(enum.Enum):
    """Where a vehicle session stands."""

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
    GROUNDED = "grounded"  # kept out of the flight before take-off: no setpoint, no command
    STOPPED = "stopped"


FLOWN_STATES = (LinkState.CONNECTED, LinkState.STREAMING, LinkState.OFFBOARD)
"""The states in which the station sends a vehicle setpoints."""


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
        global_position: Latitude [deg], longitude [deg], altitude [m] AMSL (GLOBAL_POSITION_INT),
            NaN until the first sample or without GPS.
        position_accuracy: The estimator's position error, 1 sigma, 3-D [m] (the square root of
            the trace of ODOMETRY's position covariance), NaN where the autopilot reports none.
        gps_correction: Added to the global position [m] (x north, y east, z up) in the fleet
            frame (gcs.estimation.gps_correction), zero unless the station corrects it.
        hover_thrust: The autopilot's own hover-thrust estimate, in the station's normalised
            thrust (ArduCopter's MOT_THST_HOVER, which it learns in flight), NaN where it
            reports none: the setpoints start from it (gcs.streaming.streamer).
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
    global_position: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    position_accuracy: float = math.nan
    gps_correction: Array = field(default_factory=lambda: np.zeros(3))
    hover_thrust: float = math.nan

    @property
    def airborne(self) -> bool:
        return self.armed and self.landed_state not in ("ON_GROUND", "UNKNOWN")


class VehicleSession(Protocol):
    """One vehicle as the station drives it.

    Attributes:
        index: The vehicle's index in the fleet.
        telemetry: Its latest telemetry (updated by the session).
        state: Where the session stands; changed only through `set_state`.
        braking: What its own failsafe flies when setpoints stop, once connected
            (`gcs.vehicles.autopilots.braking`; None: not known).
        loss_timeout: [s] The setpoint silence after which that failsafe takes it out of
            offboard, read from the vehicle once connected (None: not known).
    """

    index: int
    state: LinkState

    @property
    def telemetry(self) -> Telemetry: ...

    @property
    def braking(self) -> FailsafeBraking | None: ...

    @property
    def loss_timeout(self) -> float | None: ...

    def set_state(self, state: LinkState, reason: str = "") -> None:
        """Change (and log) the state."""

    async def connect(self) -> None:
        """Connect and wait for the first position and heartbeat; state CONNECTED after."""

    async def arm(self) -> None: ...

    async def takeoff(self, altitude: float) -> None:
        """Take off to `altitude` [m] above home and return once there (state CONNECTED)."""

    def send_attitude(self, roll: float, pitch: float, yaw: float, thrust: float) -> bool:
        """One attitude [rad] + normalised thrust setpoint; False when nothing was sent."""

    def keepalive(self, now: float) -> None:
        """Called by the setpoint streamer at every tick (clock time `now` [s]): whatever the
        link must send while the streamer runs (an autopilot's extra GCS heartbeats)."""

    async def start_offboard(self) -> None:
        """Switch to offboard (setpoints must be streaming); state OFFBOARD after."""

    def release(self, reason: str) -> None:
        """Stop every setpoint to this vehicle without commanding it a mode."""

    async def resume(self) -> None:
        """Take the vehicle back after a failsafe the station caused: its setpoint stream may
        start again (state CONNECTED; `start_offboard` next)."""

    def end(self) -> None:
        """End the setpoint stream for the end of the flight (state ENDING)."""

    async def hold(self) -> None: ...

    async def land(self) -> None: ...

    async def stop(self) -> None:
        """Release every resource (idempotent); state STOPPED after."""


class SessionFactory(Protocol):
    """Makes the station's vehicle sessions and owns what they share."""

    def create(
        self, index: int, vehicle: VehicleConfig, clock: Callable[[], float]
    ) -> VehicleSession:
        """The session of vehicle `index`, timestamps from `clock` [s]."""

    def close(self) -> None:
        """Release what the sessions shared (after every session has stopped)."""
