"""One simulated vehicle: physics, flight modes and a PX4-like MAVLink endpoint.

Layers (each knows only the one below): :class:`sim.link.MavlinkLink` (codec + UDP) under
:class:`SimVehicle` (message handlers, commands, parameters, telemetry streams, offboard
timeout) over :class:`sim.physics.Quadrotor` and :class:`sim.control.PositionController`.

Time: the vehicle lives in simulated seconds since its fleet started (``self.time``), which
the fleet advances; in real-time runs this is the event loop clock.
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

from .control import PositionController
from .exceptions import ParamsError
from .link import Address, MavlinkLink, mavlink
from .modes import MAIN_AUTO, Mode, mode_from_px4
from .params import VehicleParams
from .physics import AttitudeCommand, Quadrotor
from .quaternion import euler_from_quaternion, is_unit_quaternion, quaternion_from_euler, wrap_pi

logger = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]

HEARTBEAT_PERIOD = 1.0
"""Seconds between HEARTBEATs."""
TELEMETRY_PERIOD = 0.02
"""Seconds between LOCAL_POSITION_NED / ATTITUDE / ATTITUDE_QUATERNION."""
GLOBAL_POSITION_PERIOD = 0.1
"""Seconds between GLOBAL_POSITION_INT (raise it with SET_MESSAGE_INTERVAL if needed)."""
MIN_STREAM_INTERVAL = 0.004
"""Fastest stream a client may ask for with SET_MESSAGE_INTERVAL, in [s] (250 Hz)."""
BRAKE_LEAD = 0.4
"""HOLD entered while moving holds the position reached ``BRAKE_LEAD`` [s] ahead."""
TAKEOFF_DONE_TOLERANCE = 0.15
"""TAKEOFF switches to HOLD within this distance [m] of the takeoff altitude."""
LAND_DISARM_DELAY = 1.0
"""LAND disarms after this many seconds on the ground."""
LAND_SPEED = 0.7
"""Descent speed of LAND in [m/s]."""
CONTROL_RATE_HZ = 50.0
"""Rate of the internal position controller in [Hz] (the attitude and thrust lags and the
integration run at the physics rate); it also runs at once after a mode or arming change."""
FORCE_MAGIC = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight (PX4)."""

M = mavlink
RESULT_NAMES = {
    M.MAV_RESULT_ACCEPTED: "ACCEPTED",
    M.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
    M.MAV_RESULT_DENIED: "DENIED",
    M.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    M.MAV_RESULT_FAILED: "FAILED",
}

SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_PREARM_CHECK
)

CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
)

EARTH_RADIUS = 6378137.0
"""WGS84 equatorial radius in [m], for the flat-earth NED -> lat/lon used in telemetry."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of the parameter protocol, bound to a :class:`VehicleParams` field.

    Attributes:
        name: MAVLink parameter id (at most 16 characters).
        field: The VehicleParams field it reads and writes, or None for read-only values.
        scale: Parameter value = field value * scale (e.g. rad -> deg).
        read_only_value: Value of a read-only parameter.
    """

    name: str
    field: str | None
    scale: float = 1.0
    read_only_value: float = 0.0


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("MPC_THR_HOVER", "hover_thrust"),
    ParamSpec("SIM_MASS", "mass"),
    ParamSpec("SIM_ATT_TAU", "attitude_tau"),
    ParamSpec("SIM_THR_TAU", "thrust_tau"),
    ParamSpec("SIM_DRAG", "drag"),
    ParamSpec("SIM_GUST_STD", "gust_std"),
    ParamSpec("MPC_TILTMAX_AIR", "max_tilt", scale=180.0 / math.pi),
    ParamSpec("COM_OF_LOSS_T", "offboard_timeout"),
    ParamSpec("MIS_TAKEOFF_ALT", "takeoff_altitude"),
    ParamSpec("MAV_SYS_ID", None),
)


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


@dataclass(frozen=True)
class Setpoint:
    """The last valid offboard setpoint.

    Attributes:
        time: Simulated time it arrived, in [s].
        attitude: Attitude + thrust command (SET_ATTITUDE_TARGET), or None.
        position, velocity, acceleration: NED targets (SET_POSITION_TARGET_LOCAL_NED);
            None where ignored.
        yaw: Yaw target in [rad] for a position setpoint, None to keep the heading.
    """

    time: float
    attitude: AttitudeCommand | None = None
    position: Vec3 | None = None
    velocity: Vec3 | None = None
    acceleration: Vec3 | None = None
    yaw: float | None = None


class CommandRejected(Exception):
    """Internal: a command answered with a result other than ACCEPTED."""

    def __init__(self, result: int, reason: str) -> None:
        self.result = result
        self.reason = reason
        super().__init__(reason)


class SimVehicle:
    """One simulated PX4-like multicopter.

    Args:
        index: 0-based index in the fleet; the MAVLink system id is ``index + 1``.
        position_ned: Spawn position in the local NED frame [m]; ground is z = 0.
        yaw: Spawn heading in [rad].
        airborne: True spawns hovering, armed, in HOLD; False landed and disarmed.
        params: Physical and protocol parameters.
        destinations: Where telemetry goes, e.g. ``[("127.0.0.1", 14540 + index)]``.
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
        self.sysid = index + 1
        self.params = params
        seed = None if params.seed is None else params.seed + index
        self.rng = random.Random(seed)
        self.physics = Quadrotor(params, position_ned, yaw, airborne=airborne, rng=self.rng)
        self.controller = PositionController(params.hover_thrust, params.max_tilt)
        self.link = MavlinkLink(self.sysid, 1, destinations, self._on_message)
        self.time = 0.0
        self.mode = Mode.HOLD
        self.armed = airborne
        self.alive = True
        self.hold_position: Vec3 = self.position
        self.hold_yaw = self.physics.yaw
        self.setpoint: Setpoint | None = None
        self._applied: Setpoint | None = None
        self._landed_since: float | None = None
        self._control_divider = max(1, round(params.physics_rate_hz / CONTROL_RATE_HZ))
        self._control_count = 0
        self._control_dirty = True
        self._takeoff_z = 0.0
        self.streams: dict[int, float] = {}
        self._next_due: dict[int, float] = {}
        self._builders: dict[int, Callable[[], Any]] = {
            M.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            M.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            M.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self._extended_sys_state,
            M.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: self._gps_raw_int,
            M.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
        }
        self._default_streams = {
            M.MAVLINK_MSG_ID_HEARTBEAT: HEARTBEAT_PERIOD,
            M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: TELEMETRY_PERIOD,
            M.MAVLINK_MSG_ID_ATTITUDE: TELEMETRY_PERIOD,
            M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: TELEMETRY_PERIOD,
            M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: GLOBAL_POSITION_PERIOD,
            M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
            M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.2,
            M.MAVLINK_MSG_ID_HOME_POSITION: 2.0,
            M.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
            M.MAVLINK_MSG_ID_VFR_HUD: 0.25,
        }
        for msg_id, period in self._default_streams.items():
            self._set_stream(msg_id, period)
        self.rejected_messages = 0
        self.dropped_messages = 0

    # state -------------------------------------------------------------------------------
    @property
    def position(self) -> Vec3:
        p = self.physics
        return (p.x, p.y, p.z)

    @property
    def velocity(self) -> Vec3:
        p = self.physics
        return (p.vx, p.vy, p.vz)

    @property
    def landed(self) -> bool:
        return self.physics.on_ground

    def truth(self) -> TruthState:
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

    def _set_mode(self, mode: Mode, reason: str) -> None:
        if mode is self.mode:
            return
        logger.info("sysid %s: mode %s -> %s (%s)", self.sysid, self.mode.name, mode.name, reason)
        self.mode = mode
        self._applied = None
        self._control_dirty = True
        self._announce()
        if mode in (Mode.HOLD, Mode.POSCTL):
            p = self.physics
            if p.on_ground:
                self.hold_position = (p.x, p.y, 0.0)
            else:
                self.hold_position = (
                    p.x + p.vx * BRAKE_LEAD,
                    p.y + p.vy * BRAKE_LEAD,
                    min(0.0, p.z + p.vz * BRAKE_LEAD),
                )
            self.hold_yaw = p.yaw
        elif mode is Mode.LAND:
            self.hold_position = (self.physics.x, self.physics.y, 0.0)
            self.hold_yaw = self.physics.yaw
            self._landed_since = None
        elif mode is Mode.TAKEOFF:
            self.hold_position = (self.physics.x, self.physics.y, self._takeoff_z)
            self.hold_yaw = self.physics.yaw

    def _announce(self) -> None:
        """Send a HEARTBEAT (and EXTENDED_SYS_STATE) at the next tick, not a period later."""
        for msg_id in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            if msg_id in self._next_due:
                self._next_due[msg_id] = self.time

    def _set_armed(self, armed: bool, reason: str) -> None:
        if armed == self.armed:
            return
        logger.info("sysid %s: %s (%s)", self.sysid, "armed" if armed else "disarmed", reason)
        self.armed = armed
        self.physics.motors_on = armed
        self._control_dirty = True
        self._announce()
        if armed and self.mode in (Mode.HOLD, Mode.POSCTL):
            self.hold_position = self.position
            self.hold_yaw = self.physics.yaw

    def set_params(self, params: VehicleParams) -> None:
        self.params = params
        self.physics.set_params(params)
        self.controller.configure(params.hover_thrust, params.max_tilt)

    # physics -----------------------------------------------------------------------------
    def _control_due(self) -> bool:
        """True on the steps where the position controller runs (CONTROL_RATE_HZ)."""
        if self._control_dirty or self._control_count <= 0:
            self._control_dirty = False
            self._control_count = self._control_divider
            return True
        return False

    def step(self) -> None:
        """One fixed physics step: flight-mode logic, control, integration."""
        if not self.alive:
            return
        p = self.physics
        self.time += p.dt
        self._control_count -= 1
        mode = self.mode
        if mode is Mode.OFFBOARD:
            sp = self.setpoint
            if sp is None or self.time - sp.time > self.params.offboard_timeout:
                age = math.inf if sp is None else self.time - sp.time
                logger.warning(
                    "sysid %s: offboard setpoints lost for %.2f s > %.2f s, failsafe HOLD",
                    self.sysid,
                    age,
                    self.params.offboard_timeout,
                )
                self._set_mode(Mode.HOLD, "offboard timeout")
            elif sp.attitude is not None:
                if sp is not self._applied:  # body-rate commands integrate in place
                    p.set_command(sp.attitude)
                    self._applied = sp
            elif self._control_due() or sp is not self._applied:
                self._applied = sp
                yaw = sp.yaw if sp.yaw is not None else self.hold_yaw
                p.set_command(
                    self.controller.update(
                        (p.x, p.y, p.z),
                        (p.vx, p.vy, p.vz),
                        yaw,
                        target_position=sp.position,
                        target_velocity=sp.velocity or (0.0, 0.0, 0.0),
                        target_acceleration=sp.acceleration or (0.0, 0.0, 0.0),
                    )
                )
        if self.mode is not Mode.OFFBOARD:
            self._auto_step()
        p.step()

    def _auto_step(self) -> None:
        p = self.physics
        mode = self.mode
        target = self.hold_position
        if mode is Mode.TAKEOFF and abs(p.z - self._takeoff_z) < TAKEOFF_DONE_TOLERANCE:
            self._set_mode(Mode.HOLD, "takeoff altitude reached")
            target = self.hold_position
        velocity_ff: Vec3 = (0.0, 0.0, 0.0)
        if mode is Mode.LAND:
            if p.on_ground:
                if self._landed_since is None:
                    self._landed_since = self.time
                elif self.armed and self.time - self._landed_since > LAND_DISARM_DELAY:
                    self._set_armed(False, "landed")
            target = (target[0], target[1], p.z)
            velocity_ff = (0.0, 0.0, LAND_SPEED)
        if not self._control_due():
            return
        if not self.armed:
            p.set_command(AttitudeCommand(0.0, 0.0, p.yaw, 0.0))
            return
        if p.on_ground and mode in (Mode.HOLD, Mode.POSCTL, Mode.LAND):
            # Armed on the ground and not asked to climb: idle.
            p.set_command(AttitudeCommand(0.0, 0.0, p.yaw, 0.1 * self.params.hover_thrust))
            return
        p.set_command(
            self.controller.update(
                (p.x, p.y, p.z),
                (p.vx, p.vy, p.vz),
                self.hold_yaw,
                target_position=target,
                target_velocity=velocity_ff,
            )
        )

    # telemetry ---------------------------------------------------------------------------
    def _set_stream(self, msg_id: int, period: float) -> None:
        if period <= 0.0:
            self.streams.pop(msg_id, None)
            self._next_due.pop(msg_id, None)
            return
        self.streams[msg_id] = period
        self._next_due[msg_id] = self.time

    def send_due(self, now: float) -> None:
        """Send every stream whose period has elapsed by ``now`` [s]."""
        if not self.alive:
            return
        for msg_id, due in self._next_due.items():
            if now >= due:
                period = self.streams[msg_id]
                due += period
                if due < now - period:  # fell behind (stalled loop): do not burst
                    due = now + period
                self._next_due[msg_id] = due
                try:
                    self.link.send(self._builders[msg_id]())
                except Exception:  # one unencodable message must not stop the fleet's loop
                    self.dropped_messages += 1
                    logger.exception("sysid %s: telemetry message %d not sent", self.sysid, msg_id)

    @property
    def time_boot_ms(self) -> int:
        return int(self.time * 1000.0) & 0xFFFFFFFF

    def _noisy(self, values: Vec3, std: float) -> Vec3:
        if std <= 0.0:
            return values
        g = self.rng.gauss
        return (values[0] + g(0.0, std), values[1] + g(0.0, std), values[2] + g(0.0, std))

    def _measured_attitude(self) -> Vec3:
        p = self.physics
        return self._noisy((p.roll, p.pitch, p.yaw), self.params.attitude_noise_std)

    def _lat_lon_alt(self, x: float, y: float, z: float) -> tuple[int, int, int]:
        prm = self.params
        lat = prm.home_lat_deg + math.degrees(x / EARTH_RADIUS)
        lon = prm.home_lon_deg + math.degrees(
            y / (EARTH_RADIUS * math.cos(math.radians(prm.home_lat_deg)))
        )
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((prm.home_alt_m - z) * 1000))

    def _heartbeat(self) -> Any:
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.mode.main == MAIN_AUTO:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        if self.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if self.armed else M.MAV_STATE_STANDBY
        return self.link.encoder.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, self.mode.custom_mode, status, 3
        )

    def _local_position_ned(self) -> Any:
        prm = self.params
        x, y, z = self._noisy(self.position, prm.position_noise_std)
        vx, vy, vz = self._noisy(self.velocity, prm.velocity_noise_std)
        return self.link.encoder.local_position_ned_encode(self.time_boot_ms, x, y, z, vx, vy, vz)

    def _attitude(self) -> Any:
        p = self.physics
        roll, pitch, yaw = self._measured_attitude()
        return self.link.encoder.attitude_encode(
            self.time_boot_ms, roll, pitch, yaw, p.roll_rate, p.pitch_rate, p.yaw_rate
        )

    def _attitude_quaternion(self) -> Any:
        p = self.physics
        w, x, y, z = quaternion_from_euler(*self._measured_attitude())
        return self.link.encoder.attitude_quaternion_encode(
            self.time_boot_ms, w, x, y, z, p.roll_rate, p.pitch_rate, p.yaw_rate
        )

    def _global_position_int(self) -> Any:
        prm = self.params
        x, y, z = self._noisy(self.position, prm.position_noise_std)
        vx, vy, vz = self._noisy(self.velocity, prm.velocity_noise_std)
        lat, lon, alt = self._lat_lon_alt(x, y, z)

        def cm(v: float) -> int:
            return max(-32767, min(32767, int(round(v * 100.0))))

        hdg = int(round(math.degrees(self.physics.yaw) % 360.0 * 100.0)) % 36000
        return self.link.encoder.global_position_int_encode(
            self.time_boot_ms, lat, lon, alt, int(round(-z * 1000.0)), cm(vx), cm(vy), cm(vz), hdg
        )

    def _sys_status(self) -> Any:
        return self.link.encoder.sys_status_encode(
            SENSORS, SENSORS, SENSORS, 100, 16000, -1, 100, 0, 0, 0, 0, 0, 0
        )

    def _landed_state(self) -> int:
        if self.physics.on_ground:
            return int(M.MAV_LANDED_STATE_ON_GROUND)
        if self.mode is Mode.TAKEOFF:
            return int(M.MAV_LANDED_STATE_TAKEOFF)
        if self.mode is Mode.LAND:
            return int(M.MAV_LANDED_STATE_LANDING)
        return int(M.MAV_LANDED_STATE_IN_AIR)

    def _extended_sys_state(self) -> Any:
        return self.link.encoder.extended_sys_state_encode(
            M.MAV_VTOL_STATE_UNDEFINED, self._landed_state()
        )

    def _home_position(self) -> Any:
        lat, lon, alt = self._lat_lon_alt(0.0, 0.0, 0.0)
        return self.link.encoder.home_position_encode(
            lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(self.time * 1e6)
        )

    def _gps_raw_int(self) -> Any:
        lat, lon, alt = self._lat_lon_alt(*self.position)
        # uint16 [cm/s], 65535 meaning unknown: a runaway vehicle must not break the encoder
        speed = min(int(round(math.hypot(self.physics.vx, self.physics.vy) * 100.0)), 65534)
        return self.link.encoder.gps_raw_int_encode(
            int(self.time * 1e6), M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, 80, 120, speed, 65535, 14
        )

    def _vfr_hud(self) -> Any:
        p = self.physics
        ground_speed = math.hypot(p.vx, p.vy)
        heading = int(round(math.degrees(p.yaw))) % 360
        return self.link.encoder.vfr_hud_encode(
            ground_speed, ground_speed, heading, int(round(p.thrust * 100.0)), -p.z, -p.vz
        )

    def _autopilot_version(self) -> Any:
        version = (1 << 24) | (14 << 16) | (0 << 8) | 255  # reads as PX4 v1.14.0 release
        return self.link.encoder.autopilot_version_encode(
            CAPABILITIES, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid
        )

    # receive -----------------------------------------------------------------------------
    def _reject(self, msg: Any, why: str) -> None:
        self.rejected_messages += 1
        logger.warning(
            "sysid %s: rejected %s from %s/%s: %s",
            self.sysid,
            msg.get_type(),
            msg.get_srcSystem(),
            msg.get_srcComponent(),
            why,
        )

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
        if target_component is not None and target_component not in (0, 1):
            return
        if msg.get_srcSystem() == self.sysid:
            return  # our own packets echoed back
        handler = self._handlers.get(msg.get_type())
        if handler is not None:
            handler(self, msg, addr)

    def _on_set_attitude_target(self, msg: Any, addr: Address) -> None:
        mask = int(msg.type_mask)
        use_attitude = not mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
        use_thrust = not mask & M.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
        rate_bits = (
            M.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
            M.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
            M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        )
        rates = (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate)
        rate_used = [not mask & bit for bit in rate_bits]
        use_rates = any(rate_used)
        if not use_attitude and not use_rates:
            self._reject(msg, f"type_mask {mask:#x} ignores both attitude and rates")
            return
        q = [float(c) for c in msg.q]
        if use_attitude and not is_unit_quaternion(q):
            self._reject(msg, f"quaternion {q} is not a finite unit quaternion")
            return
        if use_rates and not all(math.isfinite(r) for r, u in zip(rates, rate_used) if u):
            self._reject(msg, f"body rates {rates} are not finite")
            return
        thrust = float(msg.thrust)
        if use_thrust and not (math.isfinite(thrust) and 0.0 <= thrust <= 1.0):
            self._reject(msg, f"thrust {thrust} outside [0, 1]")
            return
        previous = self.setpoint.attitude if self.setpoint is not None else None
        if use_attitude:
            roll, pitch, yaw = euler_from_quaternion(q)
        else:  # rates move the attitude being tracked now
            cmd = self.physics.command
            roll, pitch, yaw = cmd.roll, cmd.pitch, cmd.yaw
        if not use_thrust:
            thrust = previous.thrust if previous is not None else self.params.hover_thrust
        body_rates = None
        if use_rates:
            r = [float(v) if u else 0.0 for v, u in zip(rates, rate_used)]
            body_rates = (r[0], r[1], r[2])
            if use_attitude:
                body_rates = None  # PX4 tracks the attitude; the rates are feed-forward only
        self.setpoint = Setpoint(
            time=self.time, attitude=AttitudeCommand(roll, pitch, yaw, thrust, body_rates)
        )

    def _on_set_position_target_local_ned(self, msg: Any, addr: Address) -> None:
        mask = int(msg.type_mask)
        frame = int(msg.coordinate_frame)
        if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_NED):
            self._reject(msg, f"coordinate_frame {frame} is not LOCAL_NED or BODY_NED")
            return
        pos_used = not mask & 0b111
        vel_used = not mask & 0b111000
        acc_used = not mask & 0b111000000
        yaw_used = not mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        if not (pos_used or vel_used or acc_used):
            self._reject(msg, f"type_mask {mask:#x} ignores position, velocity and accel")
            return
        if acc_used and mask & M.POSITION_TARGET_TYPEMASK_FORCE_SET:
            self._reject(msg, "force setpoints are not supported")
            return
        values: list[float] = []
        if pos_used:
            values += [msg.x, msg.y, msg.z]
        if vel_used:
            values += [msg.vx, msg.vy, msg.vz]
        if acc_used:
            values += [msg.afx, msg.afy, msg.afz]
        if yaw_used:
            values.append(msg.yaw)
        if not all(math.isfinite(v) for v in values):
            self._reject(msg, f"non-finite values {values}")
            return
        if frame == M.MAV_FRAME_BODY_NED and pos_used:
            self._reject(msg, "positions in BODY_NED are not supported")
            return
        c, s = math.cos(self.physics.yaw), math.sin(self.physics.yaw)

        def to_ned(v: Vec3) -> Vec3:
            if frame == M.MAV_FRAME_BODY_NED:
                return (c * v[0] - s * v[1], s * v[0] + c * v[1], v[2])
            return v

        self.setpoint = Setpoint(
            time=self.time,
            position=(float(msg.x), float(msg.y), float(msg.z)) if pos_used else None,
            velocity=to_ned((float(msg.vx), float(msg.vy), float(msg.vz))) if vel_used else None,
            acceleration=to_ned((float(msg.afx), float(msg.afy), float(msg.afz)))
            if acc_used
            else None,
            yaw=wrap_pi(float(msg.yaw)) if yaw_used else None,
        )

    # commands ----------------------------------------------------------------------------
    def _ack(self, msg: Any, command: int, result: int, addr: Address, why: str = "") -> None:
        level = logging.WARNING
        informational = (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_SET_MESSAGE_INTERVAL)
        if result == M.MAV_RESULT_ACCEPTED or command in informational:
            level = logging.INFO  # GCSs probe for many messages we do not have
        logger.log(
            level,
            "sysid %s: command %s -> %s%s",
            self.sysid,
            command,
            RESULT_NAMES.get(result, result),
            f" ({why})" if why else "",
        )
        self.link.send(
            self.link.encoder.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
            extra=addr,
        )

    def _on_command(self, msg: Any, addr: Address) -> None:
        command = int(msg.command)
        params = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            params += [float(msg.x), float(msg.y), msg.z]
        else:
            params += [msg.param5, msg.param6, msg.param7]
        handler = self._commands.get(command)
        if handler is None:
            self._ack(msg, command, M.MAV_RESULT_UNSUPPORTED, addr, "unknown command")
            return
        try:
            handler(self, params, msg, addr)
        except CommandRejected as e:
            self._ack(msg, command, e.result, addr, e.reason)
            return
        self._ack(msg, command, M.MAV_RESULT_ACCEPTED, addr)

    def _cmd_arm_disarm(self, params: list[float], msg: Any, addr: Address) -> None:
        arm, force = params[0], params[1]
        if arm == 1.0:
            if self.mode is Mode.LAND and not self.armed:
                raise CommandRejected(M.MAV_RESULT_DENIED, "arming denied in LAND")
            self._set_armed(True, "command")
        elif arm == 0.0:
            if self.armed and not self.physics.on_ground and force != FORCE_MAGIC:
                raise CommandRejected(M.MAV_RESULT_DENIED, "disarm denied in flight")
            self._set_armed(False, "command")
        else:
            raise CommandRejected(M.MAV_RESULT_DENIED, f"param1 {arm} is neither 0 nor 1")

    def _offboard_stream_ok(self) -> bool:
        sp = self.setpoint
        return sp is not None and self.time - sp.time <= min(0.5, self.params.offboard_timeout)

    def _request_mode(self, mode: Mode) -> None:
        if mode is Mode.OFFBOARD and not self._offboard_stream_ok():
            raise CommandRejected(
                M.MAV_RESULT_TEMPORARILY_REJECTED, "offboard needs a running setpoint stream"
            )
        if mode is Mode.TAKEOFF:
            if not self.armed:
                raise CommandRejected(M.MAV_RESULT_TEMPORARILY_REJECTED, "takeoff while disarmed")
            self._takeoff_z = -self.params.takeoff_altitude
        self._set_mode(mode, "commanded")

    def _cmd_set_mode(self, params: list[float], msg: Any, addr: Address) -> None:
        base, main, sub = params[0], params[1], params[2]
        if not all(math.isfinite(v) for v in (base, main, sub)):
            raise CommandRejected(M.MAV_RESULT_DENIED, f"non-finite mode {params[:3]}")
        if not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, "only PX4 custom modes are flown")
        mode = mode_from_px4(int(main), int(sub))
        if mode is None:
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, f"PX4 mode {int(main)}/{int(sub)}")
        self._request_mode(mode)

    def _on_set_mode(self, msg: Any, addr: Address) -> None:
        """SET_MODE (#11), the older way (pymavlink ``set_mode``); answered with an ACK too."""
        custom = int(msg.custom_mode)
        params = [float(msg.base_mode), float((custom >> 16) & 0xFF), float((custom >> 24) & 0xFF)]
        try:
            self._cmd_set_mode(params, msg, addr)
        except CommandRejected as e:
            self._ack(msg, M.MAV_CMD_DO_SET_MODE, e.result, addr, e.reason)
            return
        self._ack(msg, M.MAV_CMD_DO_SET_MODE, M.MAV_RESULT_ACCEPTED, addr)

    def _cmd_takeoff(self, params: list[float], msg: Any, addr: Address) -> None:
        if not self.armed:
            raise CommandRejected(M.MAV_RESULT_TEMPORARILY_REJECTED, "takeoff while disarmed")
        altitude = params[6]
        height = self.params.takeoff_altitude
        if math.isfinite(altitude):
            height = altitude - self.params.home_alt_m
            if not 0.5 <= height <= 100.0:
                raise CommandRejected(
                    M.MAV_RESULT_DENIED, f"takeoff altitude {altitude} AMSL is {height:.1f} m up"
                )
        self._takeoff_z = -height
        self._set_mode(Mode.TAKEOFF, "takeoff command")
        self.hold_position = (self.physics.x, self.physics.y, self._takeoff_z)

    def _cmd_land(self, params: list[float], msg: Any, addr: Address) -> None:
        if not self.armed and self.physics.on_ground:
            raise CommandRejected(M.MAV_RESULT_DENIED, "already landed and disarmed")
        self._set_mode(Mode.LAND, "land command")

    def _cmd_set_message_interval(self, params: list[float], msg: Any, addr: Address) -> None:
        msg_id, interval_us = params[0], params[1]
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            raise CommandRejected(M.MAV_RESULT_DENIED, f"non-finite {params[:2]}")
        mid = int(msg_id)
        if mid not in self._builders or mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, f"message {mid} cannot be streamed")
        if interval_us == -1:
            self._set_stream(mid, 0.0)
        elif interval_us == 0:
            self._set_stream(mid, self._default_streams.get(mid, 0.0))
        elif interval_us > 0:
            self._set_stream(mid, max(MIN_STREAM_INTERVAL, interval_us * 1e-6))
        else:
            raise CommandRejected(M.MAV_RESULT_DENIED, f"interval {interval_us} us")

    def _cmd_get_message_interval(self, params: list[float], msg: Any, addr: Address) -> None:
        mid = int(params[0]) if math.isfinite(params[0]) else -1
        if mid not in self._builders:
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, f"message {mid} unknown")
        period = self.streams.get(mid, 0.0)
        interval = int(round(period * 1e6)) if period > 0 else -1
        self.link.send(self.link.encoder.message_interval_encode(mid, interval), extra=addr)

    def _cmd_request_message(self, params: list[float], msg: Any, addr: Address) -> None:
        mid = int(params[0]) if math.isfinite(params[0]) else -1
        builder = self._builders.get(mid)
        if builder is None:
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, f"message {mid} unknown")
        self.link.send(builder(), extra=addr)

    def _cmd_capabilities(self, params: list[float], msg: Any, addr: Address) -> None:
        self.link.send(self._autopilot_version(), extra=addr)

    # parameters --------------------------------------------------------------------------
    def param_value(self, spec: ParamSpec) -> float:
        if spec.field is None:
            return float(self.sysid) if spec.name == "MAV_SYS_ID" else spec.read_only_value
        return float(getattr(self.params, spec.field)) * spec.scale

    def _send_param(self, index: int, addr: Address) -> None:
        spec = PARAMS[index]
        self.link.send(
            self.link.encoder.param_value_encode(
                spec.name.encode(),
                self.param_value(spec),
                M.MAV_PARAM_TYPE_REAL32,
                len(PARAMS),
                index,
            ),
            extra=addr,
        )

    def _on_param_request_list(self, msg: Any, addr: Address) -> None:
        for index in range(len(PARAMS)):
            self._send_param(index, addr)

    @staticmethod
    def _param_name(raw: Any) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", errors="replace")
        return str(raw).split("\x00", 1)[0]

    def _find_param(self, name: str) -> int | None:
        for index, spec in enumerate(PARAMS):
            if spec.name == name:
                return index
        return None

    def _on_param_request_read(self, msg: Any, addr: Address) -> None:
        index = int(msg.param_index)
        if index < 0:
            found = self._find_param(self._param_name(msg.param_id))
            if found is None:
                self._reject(msg, f"unknown parameter {self._param_name(msg.param_id)!r}")
                return
            index = found
        if index >= len(PARAMS):
            self._reject(msg, f"parameter index {index} >= {len(PARAMS)}")
            return
        self._send_param(index, addr)

    def _on_param_set(self, msg: Any, addr: Address) -> None:
        name = self._param_name(msg.param_id)
        index = self._find_param(name)
        if index is None:
            self._reject(msg, f"unknown parameter {name!r}")
            return
        spec = PARAMS[index]
        value = float(msg.param_value)
        try:
            if spec.field is None:
                raise ParamsError(name, value, "nothing: the parameter is read-only")
            if int(msg.param_type) != M.MAV_PARAM_TYPE_REAL32:
                raise ParamsError(name, value, "param_type MAV_PARAM_TYPE_REAL32")
            if not math.isfinite(value):
                raise ParamsError(name, value, "a finite number")
            changes: dict[str, Any] = {spec.field: value / spec.scale}
            new = replace(self.params, **changes)
        except (ParamsError, TypeError) as e:
            self._reject(msg, str(e))
        else:
            logger.info("sysid %s: param %s = %s", self.sysid, name, value)
            self.set_params(new)
        self._send_param(index, addr)  # echo the value now in force, as PX4 does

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

    _handlers: dict[str, Callable[[SimVehicle, Any, Address], None]] = {
        "SET_ATTITUDE_TARGET": _on_set_attitude_target,
        "SET_POSITION_TARGET_LOCAL_NED": _on_set_position_target_local_ned,
        "COMMAND_LONG": _on_command,
        "COMMAND_INT": _on_command,
        "SET_MODE": _on_set_mode,
        "PARAM_REQUEST_LIST": _on_param_request_list,
        "PARAM_REQUEST_READ": _on_param_request_read,
        "PARAM_SET": _on_param_set,
        "TIMESYNC": _on_timesync,
        "MISSION_REQUEST_LIST": _on_mission_request_list,
    }
    _commands: dict[int, Callable[[SimVehicle, list[float], Any, Address], None]] = {
        M.MAV_CMD_COMPONENT_ARM_DISARM: _cmd_arm_disarm,
        M.MAV_CMD_DO_SET_MODE: _cmd_set_mode,
        M.MAV_CMD_NAV_TAKEOFF: _cmd_takeoff,
        M.MAV_CMD_NAV_LAND: _cmd_land,
        M.MAV_CMD_SET_MESSAGE_INTERVAL: _cmd_set_message_interval,
        M.MAV_CMD_GET_MESSAGE_INTERVAL: _cmd_get_message_interval,
        M.MAV_CMD_REQUEST_MESSAGE: _cmd_request_message,
        M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _cmd_capabilities,
    }
