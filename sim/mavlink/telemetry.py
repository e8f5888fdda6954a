"""The telemetry table of one vehicle: which messages it streams, how often, and how each is built.

Eleven builders read the firmware state and the physics (with the configured sensor noise) and
encode one MAVLink message each; ten of them stream at PX4-like default periods that a client may
change with MAV_CMD_SET_MESSAGE_INTERVAL, and any may be asked for once with
MAV_CMD_REQUEST_MESSAGE (:mod:`sim.mavlink.commands`).
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Callable
from typing import Any

from flightmath.quaternion import quaternion_from_euler
from sim.autopilot.firmware import Firmware
from sim.autopilot.modes import MAIN_AUTO
from sim.link import MavlinkLink
from sim.link import mavlink as M

logger = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]

HEARTBEAT_PERIOD = 0.5
"""Seconds between HEARTBEATs. PX4 and ArduPilot send 1 Hz; a station's connect waits for two
(MAVSDK's, naming the autopilot, then its flight mode), so 2 Hz halves every simulated flight's
start (the PX4 and ArduCopter SITL tests fly the 1 Hz ones). A mode change is announced at
once either way (`announce`)."""
TELEMETRY_PERIOD = 0.02
"""Seconds between LOCAL_POSITION_NED / ATTITUDE / ATTITUDE_QUATERNION."""
GLOBAL_POSITION_PERIOD = 0.1
"""Seconds between GLOBAL_POSITION_INT (raise it with SET_MESSAGE_INTERVAL if needed)."""
MIN_STREAM_INTERVAL = 0.004
"""Fastest stream a client may ask for with SET_MESSAGE_INTERVAL, in [s] (250 Hz)."""

DEFAULT_PERIODS: dict[int, float] = {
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
"""Stream periods in [s] a vehicle starts with (and returns to on an interval of 0)."""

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


FLIGHT_CUSTOM_VERSION = b"swarmsim"
"""AUTOPILOT_VERSION.flight_custom_version (PX4 puts its git hash there): says to a station
that this PX4 is our simulator, which brakes like PX4 (sim.autopilot.braking) but has its own
measured braking envelope."""


class Telemetry:
    """The streams of one vehicle and the builders behind them.

    Args:
        sysid: MAVLink system id (AUTOPILOT_VERSION carries it).
        link: Where messages are encoded and sent.
        firmware: The state reported (mode, arming, time, params) and its physics.
        rng: Source of the sensor noise.

    Attributes:
        streams: Message id -> period in [s] of every message streamed now.
        dropped_messages: Messages that could not be encoded (e.g. a runaway vehicle's
            position overflowing int32), logged and skipped.
    """

    def __init__(
        self, sysid: int, link: MavlinkLink, firmware: Firmware, rng: random.Random
    ) -> None:
        self.sysid = sysid
        self.link = link
        self.firmware = firmware
        self.rng = rng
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
            M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
        }
        for msg_id, period in DEFAULT_PERIODS.items():
            self.set_stream(msg_id, period)
        self.dropped_messages = 0

    # the table ---------------------------------------------------------------------------
    def knows(self, msg_id: int) -> bool:
        """True if this vehicle can build message ``msg_id``."""
        return msg_id in self._builders

    def build(self, msg_id: int) -> Any:
        """Message ``msg_id`` encoded now (KeyError if unknown; see :meth:`knows`)."""
        return self._builders[msg_id]()

    def set_stream(self, msg_id: int, period: float) -> None:
        """Stream ``msg_id`` every ``period`` [s] from now on; 0 or less stops it."""
        if period <= 0.0:
            self.streams.pop(msg_id, None)
            self._next_due.pop(msg_id, None)
            return
        self.streams[msg_id] = period
        self._next_due[msg_id] = self.firmware.time

    def announce(self) -> None:
        """Send a HEARTBEAT (and EXTENDED_SYS_STATE) at the next tick, not a period later."""
        for msg_id in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE):
            if msg_id in self._next_due:
                self._next_due[msg_id] = self.firmware.time

    def send_due(self, now: float) -> None:
        """Send every stream whose period has elapsed by ``now`` [s]."""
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

    # helpers -----------------------------------------------------------------------------
    @property
    def time_boot_ms(self) -> int:
        return int(self.firmware.time * 1000.0) & 0xFFFFFFFF

    def _noisy(self, values: Vec3, std: float) -> Vec3:
        if std <= 0.0:
            return values
        g = self.rng.gauss
        return (values[0] + g(0.0, std), values[1] + g(0.0, std), values[2] + g(0.0, std))

    def _measured_attitude(self) -> Vec3:
        p = self.firmware.physics
        return self._noisy((p.roll, p.pitch, p.yaw), self.firmware.params.attitude_noise_std)

    def _measured_position_velocity(self) -> tuple[Vec3, Vec3]:
        p = self.firmware.physics
        prm = self.firmware.params
        position = self._noisy((p.x, p.y, p.z), prm.position_noise_std)
        return position, self._noisy((p.vx, p.vy, p.vz), prm.velocity_noise_std)

    def _lat_lon_alt(self, x: float, y: float, z: float) -> tuple[int, int, int]:
        prm = self.firmware.params
        lat = prm.home_lat_deg + math.degrees(x / EARTH_RADIUS)
        lon = prm.home_lon_deg + math.degrees(
            y / (EARTH_RADIUS * math.cos(math.radians(prm.home_lat_deg)))
        )
        return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((prm.home_alt_m - z) * 1000))

    # builders ----------------------------------------------------------------------------
    def _heartbeat(self) -> Any:
        fw = self.firmware
        base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | M.MAV_MODE_FLAG_STABILIZE_ENABLED
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if fw.mode.main == MAIN_AUTO:
            base |= M.MAV_MODE_FLAG_AUTO_ENABLED
        if fw.armed:
            base |= M.MAV_MODE_FLAG_SAFETY_ARMED
        status = M.MAV_STATE_ACTIVE if fw.armed else M.MAV_STATE_STANDBY
        return self.link.encoder.heartbeat_encode(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base, fw.mode.custom_mode, status, 3
        )

    def _local_position_ned(self) -> Any:
        (x, y, z), (vx, vy, vz) = self._measured_position_velocity()
        return self.link.encoder.local_position_ned_encode(self.time_boot_ms, x, y, z, vx, vy, vz)

    def _attitude(self) -> Any:
        p = self.firmware.physics
        roll, pitch, yaw = self._measured_attitude()
        return self.link.encoder.attitude_encode(
            self.time_boot_ms, roll, pitch, yaw, p.roll_rate, p.pitch_rate, p.yaw_rate
        )

    def _attitude_quaternion(self) -> Any:
        p = self.firmware.physics
        w, x, y, z = quaternion_from_euler(*self._measured_attitude())
        return self.link.encoder.attitude_quaternion_encode(
            self.time_boot_ms, w, x, y, z, p.roll_rate, p.pitch_rate, p.yaw_rate
        )

    def _global_position_int(self) -> Any:
        (x, y, z), (vx, vy, vz) = self._measured_position_velocity()
        lat, lon, alt = self._lat_lon_alt(x, y, z)

        def cm(v: float) -> int:
            return max(-32767, min(32767, int(round(v * 100.0))))

        hdg = int(round(math.degrees(self.firmware.physics.yaw) % 360.0 * 100.0)) % 36000
        return self.link.encoder.global_position_int_encode(
            self.time_boot_ms, lat, lon, alt, int(round(-z * 1000.0)), cm(vx), cm(vy), cm(vz), hdg
        )

    def _sys_status(self) -> Any:
        return self.link.encoder.sys_status_encode(
            SENSORS, SENSORS, SENSORS, 100, 16000, -1, 100, 0, 0, 0, 0, 0, 0
        )

    def _extended_sys_state(self) -> Any:
        return self.link.encoder.extended_sys_state_encode(
            M.MAV_VTOL_STATE_UNDEFINED, self.firmware.landed_state()
        )

    def _home_position(self) -> Any:
        lat, lon, alt = self._lat_lon_alt(0.0, 0.0, 0.0)
        return self.link.encoder.home_position_encode(
            lat, lon, alt, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
            int(self.firmware.time * 1e6),
        )

    def _gps_raw_int(self) -> Any:
        p = self.firmware.physics
        lat, lon, alt = self._lat_lon_alt(p.x, p.y, p.z)
        # uint16 [cm/s], 65535 meaning unknown: a runaway vehicle must not break the encoder
        speed = min(int(round(math.hypot(p.vx, p.vy) * 100.0)), 65534)
        return self.link.encoder.gps_raw_int_encode(
            int(self.firmware.time * 1e6), M.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, 80, 120, speed,
            65535, 14,
        )

    def _vfr_hud(self) -> Any:
        p = self.firmware.physics
        ground_speed = math.hypot(p.vx, p.vy)
        heading = int(round(math.degrees(p.yaw))) % 360
        return self.link.encoder.vfr_hud_encode(
            ground_speed, ground_speed, heading, int(round(p.thrust * 100.0)), -p.z, -p.vz
        )

    def autopilot_version(self) -> Any:
        """AUTOPILOT_VERSION (not streamed; sent on request)."""
        version = (1 << 24) | (14 << 16) | (0 << 8) | 255  # reads as PX4 v1.14.0 release
        return self.link.encoder.autopilot_version_encode(
            CAPABILITIES, version, 0, 0, 0, list(FLIGHT_CUSTOM_VERSION), [0] * 8, [0] * 8, 0, 0,
            self.sysid,
        )
