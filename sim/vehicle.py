"""One simulated vehicle: physics, a PX4-like firmware and a MAVLink endpoint.

Layers (each knows only the ones below): :class:`sim.link.MavlinkLink` (codec + UDP) carries
the protocol handlers of :class:`SimVehicle` (:mod:`sim.mavlink.commands`,
:mod:`sim.mavlink.offboard`, :mod:`sim.mavlink.param_protocol`) and the stream table
(:mod:`sim.mavlink.telemetry`), all over the flight logic of
:class:`sim.autopilot.firmware.Firmware`, which flies :class:`sim.physics.Quadrotor` through
:class:`sim.autopilot.control.PositionController`.

Time: the vehicle lives in simulated seconds since its fleet started (``self.time``), which
the fleet advances; in real-time runs this is the event loop clock.
"""

from __future__ import annotations

import logging
import random
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from flightmath.log_throttle import Throttle
from sim.autopilot.firmware import Firmware, Setpoint
from sim.autopilot.modes import Mode
from sim.autopilot.rejections import MessageRejected
from sim.link import Address, MavlinkLink
from sim.link import mavlink as M
from sim.mavlink.commands import Commands
from sim.mavlink.offboard import setpoint_from_attitude_target, setpoint_from_position_target
from sim.mavlink.param_protocol import ParameterProtocol
from sim.mavlink.telemetry import Telemetry
from sim.params import VehicleParams
from sim.physics import Quadrotor

logger = logging.getLogger(__name__)

REJECTION_LOG_PERIOD = 5.0
"""[s] A kind of rejected message is logged at most once per this (with a count of repeats)."""
_NUMBERS = re.compile(r"[-+]?(\d+\.?\d*(e[-+]?\d+)?|nan|inf)")

Vec3 = tuple[float, float, float]

COMPONENT_ID = 1
"""MAVLink component id of the autopilot (MAV_COMP_ID_AUTOPILOT1)."""

SYSTEM_IDS = 254
"""Vehicle system ids are 1..254 (a MAVLink id is one byte; 255 is the ground station's by
convention, e.g. QGroundControl's). Every vehicle has a port of its own, so ids repeat from
vehicle 254 on: vehicle i is system ``system_id(i)``."""


def system_id(index: int) -> int:
    """The MAVLink system id of vehicle `index` (0-based): ``index % SYSTEM_IDS + 1``."""
    return index % SYSTEM_IDS + 1


@dataclass(frozen=True)
class TruthState:
    """The true state of one vehicle (no sensor noise).

    Attributes:
        t: Simulated time in [s] since the fleet started.
        sysid: MAVLink system id.
        position_ned: [m], velocity_ned: [m/s], acceleration_ned: [m/s^2], local NED.
        roll, pitch, yaw: ZYX Euler angles in [rad].
        thrust: Actual normalised thrust.
        mode: Flight mode name (HOLD, OFFBOARD, TAKEOFF, LAND, POSCTL).
        armed: Motors armed.
        landed: Resting on the ground.
        alive: False once the vehicle was killed.
    """

    t: float
    sysid: int
    position_ned: Vec3
    velocity_ned: Vec3
    roll: float
    pitch: float
    yaw: float
    thrust: float
    mode: str
    armed: bool
    acceleration_ned: Vec3
    landed: bool
    alive: bool


class SimVehicle:
    """One simulated PX4-like multicopter.

    Args:
        index: 0-based index in the fleet; the MAVLink system id is ``system_id(index)``.
        position_ned: Spawn position in the local NED frame [m]; ground is z = 0.
        yaw: Spawn heading in [rad].
        airborne: True spawns hovering, armed, in HOLD; False landed and disarmed.
        params: Physical and protocol parameters.
        destinations: Where telemetry goes, e.g. ``[("127.0.0.1", 14540 + index)]``.

    Attributes:
        physics: The simulated airframe.
        firmware: Modes, arming, offboard failsafe and control scheduling.
        telemetry: The stream table.
        commands: COMMAND_LONG / COMMAND_INT / SET_MODE handlers.
        parameters: The parameter protocol.
        link: The MAVLink endpoint.
        rejected_messages: Messages refused as malformed or not flown.
    """

    def __init__(
        self,
        index: int,
        position_ned: Vec3,
        yaw: float,
        airborne: bool,
        params: VehicleParams,
        destinations: list[Address],
    ) -> None:
        self.index = index
        self.sysid = system_id(index)
        seed = None if params.seed is None else params.seed + index
        self.rng = random.Random(seed)
        self.physics = Quadrotor(params, position_ned, yaw, airborne=airborne, rng=self.rng)
        self.link = MavlinkLink(self.sysid, COMPONENT_ID, destinations, self._on_message)
        self.firmware = Firmware(self.sysid, params, self.physics, airborne, self._announce)
        self.telemetry = Telemetry(self.sysid, self.link, self.firmware, self.rng)
        self.commands = Commands(self.sysid, self.link, self.firmware, self.telemetry)
        self.parameters = ParameterProtocol(self.sysid, self.link, self.firmware)
        self.alive = True
        self.rejected_messages = 0
        self._handlers: dict[str, Callable[[Any, Address], None]] = {
            "SET_ATTITUDE_TARGET": self._on_set_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local_ned,
            "COMMAND_LONG": self.commands.on_command,
            "COMMAND_INT": self.commands.on_command,
            "SET_MODE": self.commands.on_set_mode,
            "PARAM_REQUEST_LIST": self.parameters.on_request_list,
            "PARAM_REQUEST_READ": self.parameters.on_request_read,
            "PARAM_SET": self.parameters.on_set,
            "TIMESYNC": self._on_timesync,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "MISSION_COUNT": self._refuse_mission,
            "MISSION_CLEAR_ALL": self._refuse_mission,
        }
        self._throttle = Throttle(logger, REJECTION_LOG_PERIOD)

    # state -------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated time in [s] since the fleet started."""
        return self.firmware.time

    @time.setter
    def time(self, value: float) -> None:
        self.firmware.time = value

    @property
    def params(self) -> VehicleParams:
        return self.firmware.params

    @property
    def mode(self) -> Mode:
        return self.firmware.mode

    @property
    def armed(self) -> bool:
        return self.firmware.armed

    @property
    def setpoint(self) -> Setpoint | None:
        """The last valid offboard setpoint, or None."""
        return self.firmware.setpoint

    @property
    def dropped_messages(self) -> int:
        """Telemetry messages that could not be encoded."""
        return self.telemetry.dropped_messages

    def truth(self) -> TruthState:
        """The true state now (no sensor noise)."""
        p = self.physics
        return TruthState(
            t=self.time,
            sysid=self.sysid,
            position_ned=(p.x, p.y, p.z),
            velocity_ned=(p.vx, p.vy, p.vz),
            roll=p.roll,
            pitch=p.pitch,
            yaw=p.yaw,
            thrust=p.thrust,
            mode=self.mode.name,
            armed=self.armed,
            acceleration_ned=(p.ax, p.ay, p.az),
            landed=p.on_ground,
            alive=self.alive,
        )

    def kill(self) -> None:
        """Go silent at once and freeze in place: the lost vehicle."""
        if self.alive:
            logger.warning("sysid %s: killed (silent, frozen)", self.sysid)
        self.alive = False
        self.link.enabled = False

    def _announce(self) -> None:
        """A mode or arming change: tell the clients at the next tick."""
        self.telemetry.announce()

    # stepping ----------------------------------------------------------------------------
    def step(self) -> None:
        """One fixed physics step: flight-mode logic, control, integration."""
        if self.alive:
            self.firmware.step()

    def send_due(self, now: float) -> None:
        """Send every stream whose period has elapsed by ``now`` [s]."""
        if self.alive:
            self.telemetry.send_due(now)

    # receive -----------------------------------------------------------------------------
    def _on_message(self, msg: Any, addr: Address) -> None:
        if not self.alive:
            return
        target_system = getattr(msg, "target_system", None)
        if target_system is not None and target_system not in (0, self.sysid):
            logger.debug(
                "sysid %s: ignored %s for sysid %s", self.sysid, msg.get_type(), target_system
            )
            return
        target_component = getattr(msg, "target_component", None)
        if target_component is not None and target_component not in (0, COMPONENT_ID):
            return
        if msg.get_srcSystem() == self.sysid:
            return  # our own packets echoed back
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return
        try:
            handler(msg, addr)
        except MessageRejected as e:
            self.rejected_messages += 1
            # one line per kind of rejection and period: a flood of bad packets does not
            # fill the log (2000 packets/s wrote 27 MB)
            self._throttle.warning(
                (msg.get_type(), _NUMBERS.sub("#", str(e))),
                "sysid %s: rejected %s from %s/%s: %s",
                self.sysid,
                msg.get_type(),
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                e,
            )

    def _on_set_attitude_target(self, msg: Any, addr: Address) -> None:
        previous = self.firmware.setpoint
        held = previous.attitude if previous is not None else None
        self.firmware.setpoint = setpoint_from_attitude_target(
            msg,
            self.time,
            tracked=self.physics.command,
            previous_thrust=held.thrust if held is not None else self.params.hover_thrust,
        )

    def _on_set_position_target_local_ned(self, msg: Any, addr: Address) -> None:
        self.firmware.setpoint = setpoint_from_position_target(msg, self.time, self.physics.yaw)

    def _refuse_mission(self, msg: Any, addr: Address) -> None:
        """MISSION_COUNT (an upload) or MISSION_CLEAR_ALL: refused with a MISSION_ACK, as PX4
        answers what it will not do, rather than left to the client's timeout."""
        self.link.send(
            self.link.encoder.mission_ack_encode(
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                M.MAV_MISSION_DENIED,
                int(getattr(msg, "mission_type", 0)),
            ),
            extra=addr,
        )
        logger.info("sysid %s: %s refused: no missions are flown", self.sysid, msg.get_type())

    def _on_mission_request_list(self, msg: Any, addr: Address) -> None:
        """No missions are flown: answer with an empty list so GCSs stop asking."""
        self.link.send(
            self.link.encoder.mission_count_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, int(msg.mission_type)
            ),
            extra=addr,
        )

    def _on_timesync(self, msg: Any, addr: Address) -> None:
        if msg.tc1 == 0:
            now_ns = int(self.time * 1e9)
            self.link.send(self.link.encoder.timesync_encode(now_ns, msg.ts1), extra=addr)
