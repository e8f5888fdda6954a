"""ArduPilot (ArduCopter): GUIDED for offboard, BRAKE for hold, explicit commands.

What it needs, as measured with ArduCopter 4.6.2 SITL (../shared/arducopter-sitl):
- Every command is a COMMAND_LONG with all seven parameters given: MAVSDK fills unused ones
  with NaN until it has seen a heartbeat naming ArduPilot, and a SET_MESSAGE_INTERVAL with NaN
  kills SITL (floating point exception).
- Modes by MAV_CMD_DO_SET_MODE with ArduCopter's custom mode numbers. ArduPilot refuses to
  arm in BRAKE ("BRAKE mode not armable"), and MAVSDK's arm from LAND switches to BRAKE
  first: arming here switches to GUIDED (GUIDED_NOGPS without GPS) itself, from any mode.
  Hold is BRAKE, which holds position whatever the sticks say (LOITER follows the throttle
  stick: SITL without RC sinks and lands in it); without GPS there is no position hold, so a
  no-GPS vehicle lands instead.
- Thrust: in GUIDED, SET_ATTITUDE_TARGET's thrust is a climb-rate request (0.5 holds) unless
  GUID_OPTIONS bit 3 (8) is set; then it is throttle (hover at MOT_THST_HOVER), and
  ATC_ANGLE_BOOST must be 0 or ArduPilot adds its own tilt compensation on top of ours. The
  station sets both, reads them back before flying, and refuses naming the parameter. The
  thrust field is then the station's normalised thrust unchanged (the same model as PX4).
- Ready: EKF_STATUS_REPORT with an absolute horizontal position (relative without GPS) and not
  in constant-position mode: ArduCopter sends LOCAL_POSITION_NED from its EKF origin ~10 s
  after start but uses GPS only ~40 s after.
- Attitude targets at least every GUID_TIMEOUT, else ArduPilot levels and holds its altitude
  (still in GUIDED, drifting: it has no offboard-loss failsafe of its own). The station streams
  at 50 Hz and lowers GUID_TIMEOUT from 3 s to 1 s; when the setpoints are released in GUIDED
  (the loop watchdog of a stalled station), BRAKE is sent at once from the watchdog's thread,
  so the station's health check sees the vehicle leave offboard, as with PX4's failsafe.
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from gcs.exceptions import VehicleCommandError
from gcs.vehicles.autopilots.ardupilot_modes import STATION_MODE_NAMES, CopterMode, EkfFlags
from gcs.vehicles.autopilots.base import (
    GLOBAL_POSITION_INT,
    Autopilot,
    AutopilotChannel,
)
from gcs.vehicles.autopilots.braking import ARDUCOPTER_SITL
from gcs.vehicles.autopilots.errors import AutopilotParameterError
from gcs.vehicles.autopilots.parameters import RequiredParameter, ensure
from gcs.vehicles.session import Telemetry

logger = logging.getLogger(__name__)

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_NAV_TAKEOFF = 22
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
EXTENDED_SYS_STATE = 245
EKF_STATUS_REPORT = 193

STOP_TYPE_MASK = 0b0000_1101_1100_0111
"""SET_POSITION_TARGET_LOCAL_NED type_mask: velocity only (position, acceleration, yaw and
yaw rate ignored: the heading is kept)."""
STOP_TIME = 0.5
"""[s] a climbing vehicle is given to stop (zero velocity target) before BRAKE."""
HOVER_THRUST_RANGE = (0.125, 0.6875)
"""ArduCopter's bounds of MOT_THST_HOVER (AP_MOTORS_THST_HOVER_MIN, _MAX)."""
MODE_TIMEOUT = 5.0
"""[s] for a mode change (or arming) to show in the HEARTBEAT."""
TAKEOFF_TOLERANCE = 0.15
"""[m] a takeoff is done this close below its height above the start."""
TAKEOFF_SETTLED_SPEED = 0.1
"""[m/s] and once the vertical speed is below this."""
STATUS_RATE = 2.0
"""[Hz] EKF_STATUS_REPORT and EXTENDED_SYS_STATE."""


GCS_TIMEOUT = 0.5
"""[s] FS_GCS_TIMEOUT the station sets: heartbeats this long missing (the link or the
station's streamer gone) and ArduCopter's GCS failsafe brakes. The station's streamer sends
HEARTBEATs every `HEARTBEAT_PERIOD`, MAVSDK's 1 Hz ones being too few for it."""
HEARTBEAT_PERIOD = 0.1
"""[s] The streamer's extra GCS heartbeats to an ArduPilot vehicle."""
FS_GCS_BRAKE_OR_LAND = 7
"""FS_GCS_ENABLE: always brake (land without a position)."""

REQUIRED_PARAMETERS = (
    RequiredParameter(
        "GUID_OPTIONS", 8, 8, "bit 3 (8) set",
        "the attitude target's thrust is then throttle, not a climb-rate request",
    ),
    RequiredParameter(
        "ATC_ANGLE_BOOST", 0, 0, "the value 0",
        "the station compensates the tilt in its thrust; ArduPilot would add its own",
    ),
    RequiredParameter(
        "GUID_TIMEOUT", 1.0, 0, "a value of at most 1 s",
        "a stalled station's last attitude target is flown this long before ArduPilot levels "
        "and holds its altitude (3 s by default)",
        at_most=True,
        integer=False,
    ),
    RequiredParameter(
        "FS_GCS_ENABLE", FS_GCS_BRAKE_OR_LAND, 0, "the value 7 (brake)",
        "when the station's heartbeats stop (its link or its streamer gone) ArduCopter's GCS "
        "failsafe must brake: in GUIDED with attitude targets it would otherwise only level "
        "and hold its altitude, drifting on at its speed",
    ),
    RequiredParameter(
        "FS_GCS_TIMEOUT", GCS_TIMEOUT, 0, f"a value of at most {GCS_TIMEOUT:g} s",
        "the GCS failsafe then brakes within the delay of the braking envelope the planner "
        "is given (5 s by default)",
        at_most=True,
        integer=False,
    ),
)  # fmt: skip


def gcs_sysid_parameter(station_system_id: int) -> RequiredParameter:
    """SYSID_MYGCS = the station's own system id: ArduCopter's GCS failsafe counts only that
    system's heartbeats (and never fires for a GCS it has not seen)."""
    return RequiredParameter(
        "SYSID_MYGCS", station_system_id, 0, f"the value {station_system_id}",
        "the station's system id: ArduCopter's GCS failsafe only watches that system's "
        "heartbeats",
    )  # fmt: skip


class ArduPilot(Autopilot):
    """ArduCopter (HEARTBEAT autopilot MAV_AUTOPILOT_ARDUPILOTMEGA).

    Attributes:
        mode: Its custom mode from the last HEARTBEAT (None before one).
        ekf_flags: Its last EKF_STATUS_REPORT flags (None before one).
        status_texts: Its last STATUSTEXT lines (for the reasons of a refusal).
        taking_off: A NAV_TAKEOFF is under way (set by `takeoff` until it is there, cleared
            by `hold`).
    """

    name = "ArduPilot"
    messages = ("HEARTBEAT", "EKF_STATUS_REPORT", "STATUSTEXT")
    takes_off_itself = True
    names_modes = True
    heartbeat_period = HEARTBEAT_PERIOD

    def __init__(self, gps: bool = True, hover_thrust: float = 0.5) -> None:
        super().__init__(gps, hover_thrust)
        self.braking = ARDUCOPTER_SITL
        self.mode: int | None = None
        self.ekf_flags: int | None = None
        self.status_texts: list[str] = []
        self.taking_off = False
        self._ending = False  # hold or land under way: a release is theirs, not a stall's

    @property
    def offboard_mode(self) -> CopterMode:
        return CopterMode.GUIDED if self.gps else CopterMode.GUIDED_NOGPS

    def mode_name(self) -> str:
        if self.mode is None:
            return "no heartbeat"
        try:
            return CopterMode(self.mode).name
        except ValueError:
            return f"custom mode {self.mode}"

    # --- what it says ----------------------------------------------------------------------

    def telemetry_intervals(
        self, follow_global: bool, attitude: bool, rate: float
    ) -> list[tuple[int, float]]:
        # ArduPilot streams nothing to a new client but its HEARTBEAT: everything is asked for
        wanted = super().telemetry_intervals(follow_global, attitude, rate)
        if not follow_global:
            wanted.append((GLOBAL_POSITION_INT, STATUS_RATE))
        return wanted + [
            (EXTENDED_SYS_STATE, STATUS_RATE),
            (EKF_STATUS_REPORT, STATUS_RATE),
        ]

    def observe(self, message: str, fields: dict[str, Any], telemetry: Telemetry) -> None:
        if message == "HEARTBEAT":
            self.mode = int(fields["custom_mode"])
            if "base_mode" in fields:
                telemetry.armed = bool(int(fields["base_mode"]) & MAV_MODE_FLAG_SAFETY_ARMED)
            try:
                mode = CopterMode(self.mode)
            except ValueError:
                telemetry.flight_mode = self.mode_name()
            else:
                telemetry.flight_mode = STATION_MODE_NAMES.get(mode, mode.name)
        elif message == "EKF_STATUS_REPORT":
            self.ekf_flags = int(fields["flags"])
        elif message == "STATUSTEXT":
            self.status_texts = [*self.status_texts[-4:], str(fields.get("text", ""))]

    def missing(self, telemetry: Telemetry, follow_global: bool) -> str | None:
        flags = self.ekf_flags
        if self.mode is None:
            return "no flight mode yet"
        if flags is None:
            return "no position estimate yet (no EKF_STATUS_REPORT)"
        if self.gps:
            if not flags & EkfFlags.POS_HORIZ_ABS or flags & EkfFlags.CONST_POS_MODE:
                return "no position estimate yet (waiting for GPS)"
        elif not flags & EkfFlags.POS_HORIZ_REL or flags & EkfFlags.CONST_POS_MODE:
            return (
                "no position estimate yet (waiting for its position source: motion capture "
                "or visual odometry)"
            )
        if telemetry.landed_state == "UNKNOWN":  # else a vehicle in the air looks landed
            return "no landed state yet (no EXTENDED_SYS_STATE)"
        return super().missing(telemetry, follow_global)

    def _refusal(self) -> str:
        texts = [t for t in self.status_texts if t]
        return f" (it said: {texts[-1]!r})" if texts else ""

    # --- what the station needs set --------------------------------------------------------

    async def configure(self, channel: AutopilotChannel) -> None:
        """GUID_OPTIONS bit 3, ATC_ANGLE_BOOST = 0, GUID_TIMEOUT <= 1 s, and the GCS failsafe
        braking (FS_GCS_ENABLE, FS_GCS_TIMEOUT, SYSID_MYGCS), written where needed and read
        back.

        Raises:
            AutopilotParameterError: a parameter could not be set as needed (named).
        """
        if not self.gps:
            raise AutopilotParameterError(
                channel.index, "FS_GCS_ENABLE", "a braking action", None,
                "without GPS ArduCopter has no position to brake to: its GCS failsafe lands, "
                "descending through the fleet, outside any braking envelope; fly it with a "
                "position source (GPS, or motion capture reported as GPS)",
            )  # fmt: skip
        values = await ensure(
            channel, (*REQUIRED_PARAMETERS, gcs_sysid_parameter(channel.station_system_id)),
            self.name,
        )  # fmt: skip
        # its GCS failsafe is what switches it out of GUIDED (GUID_TIMEOUT only levels it)
        self.loss_timeout = values["FS_GCS_TIMEOUT"]
        try:
            expo = await channel.get_param("MOT_THST_EXPO", integer=False)
        except VehicleCommandError:
            expo = float("nan")
        hover = await self.read_hover_thrust(channel)
        if hover is None:
            return
        logger.log(
            logging.WARNING if abs(hover - self.hover_thrust) > 0.05 else logging.INFO,
            "vehicle %d (ArduPilot): hover_thrust %.2f in the fleet file, MOT_THST_HOVER %.2f "
            "on the vehicle: flown from the vehicle's (it learns it in flight); MOT_THST_EXPO "
            "%.2f (ArduPilot linearises its motors' thrust with it: the throttle sent is "
            "thrust, not corrected again here)",
            channel.index, self.hover_thrust, hover, expo,
        )  # fmt: skip

    async def read_hover_thrust(self, channel: AutopilotChannel) -> float | None:
        """MOT_THST_HOVER, ArduCopter's own hover throttle (learnt in flight with
        MOT_HOVER_LEARN): in GUIDED with GUID_OPTIONS bit 3 the station's normalised hover
        thrust, kept in `channel.telemetry.hover_thrust` for the setpoints (None: not read)."""
        try:
            hover = await channel.get_param("MOT_THST_HOVER", integer=False)
        except VehicleCommandError:
            return None
        if not HOVER_THRUST_RANGE[0] <= hover <= HOVER_THRUST_RANGE[1]:
            logger.warning(
                "vehicle %d (ArduPilot): MOT_THST_HOVER %.3f is no hover thrust: the fleet "
                "file's %.2f is flown", channel.index, hover, self.hover_thrust,
            )  # fmt: skip
            return None
        channel.telemetry.hover_thrust = hover
        return hover

    # --- modes -----------------------------------------------------------------------------

    async def _wait(self, channel: AutopilotChannel, what: str, done: Any, timeout: float) -> None:
        deadline = channel.clock() + timeout
        while not done():
            if channel.clock() > deadline:
                raise VehicleCommandError(
                    channel.index,
                    what,
                    f"not seen within {timeout:g} s (mode {self.mode_name()}, armed "
                    f"{channel.telemetry.armed}){self._refusal()}",
                )
            await asyncio.sleep(0.05)

    async def set_mode(self, channel: AutopilotChannel, mode: CopterMode) -> None:
        """Switch to `mode` and wait until the HEARTBEAT shows it."""
        if self.mode == mode:
            return
        what = f"mode {mode.name}"
        await channel.command(
            what, MAV_CMD_DO_SET_MODE, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, int(mode))
        )
        await self._wait(channel, what, lambda: self.mode == mode, MODE_TIMEOUT)

    async def arm(self, channel: AutopilotChannel) -> None:
        """Arm from any landed mode: GUIDED (GUIDED_NOGPS) first, never BRAKE."""
        await self.set_mode(channel, self.offboard_mode)
        await channel.command("arm", MAV_CMD_COMPONENT_ARM_DISARM, (1.0,))
        await self._wait(channel, "arm", lambda: channel.telemetry.armed, MODE_TIMEOUT)

    async def takeoff(self, channel: AutopilotChannel, altitude: float, timeout: float) -> None:
        """NAV_TAKEOFF in GUIDED to `altitude` [m] above where it stands; done when in the air,
        within `TAKEOFF_TOLERANCE` of that height and no longer climbing.

        Raises:
            VehicleCommandError: no GPS (GUIDED_NOGPS cannot take off by itself), refused, or
                not there within `timeout` [s] (the message says what was seen).
        """
        if not self.gps:
            raise VehicleCommandError(
                channel.index,
                "takeoff",
                "ArduPilot takes off by itself only in GUIDED, which needs a position (the "
                "fleet file says gps = false): start this vehicle in the air",
            )
        tel = channel.telemetry
        z_start = float(tel.position_ned[2])
        await self.set_mode(channel, CopterMode.GUIDED)
        await channel.command("takeoff", MAV_CMD_NAV_TAKEOFF, (0, 0, 0, 0, 0, 0, altitude))
        # cleared only once there: a stop cancels this before it holds (see `hold`)
        self.taking_off = True
        await self._climb(channel, z_start, altitude, timeout)
        self.taking_off = False
        # it learnt its hover throttle in its own takeoff (MOT_HOVER_LEARN)
        before = tel.hover_thrust
        hover = await self.read_hover_thrust(channel)
        if hover is not None:
            logger.info(
                "vehicle %d (ArduPilot): MOT_THST_HOVER %.3f after its takeoff (%.3f before)",
                channel.index, hover, before,
            )  # fmt: skip

    async def _climb(
        self, channel: AutopilotChannel, z_start: float, altitude: float, timeout: float
    ) -> None:
        tel = channel.telemetry
        deadline = channel.clock() + timeout
        while True:
            height = z_start - float(tel.position_ned[2])
            climb = -float(tel.velocity_ned[2])
            if (
                tel.landed_state == "IN_AIR"
                and height >= altitude - TAKEOFF_TOLERANCE
                and abs(climb) < TAKEOFF_SETTLED_SPEED
            ):
                break
            if channel.clock() > deadline:
                raise VehicleCommandError(
                    channel.index,
                    "takeoff",
                    f"not {altitude:.2f} m above its start after {timeout:g} s: saw mode "
                    f"{self.mode_name()}, landed state {tel.landed_state}, {height:.2f} m up, "
                    f"climbing at {climb:.2f} m/s{self._refusal()}",
                )
            await asyncio.sleep(0.1)
        logger.info(
            "vehicle %d (ArduPilot): airborne, %.2f m above its start", channel.index, height
        )

    async def start_offboard(self, channel: AutopilotChannel) -> None:
        # the attitude targets already streaming take over once in GUIDED
        self._ending = False
        await self.set_mode(channel, self.offboard_mode)

    async def hold(self, channel: AutopilotChannel, streaming: bool) -> None:
        """BRAKE (arming later switches to GUIDED first); without GPS, LAND. During a takeoff
        a zero velocity target first: BRAKE would keep the takeoff's vertical target."""
        self._ending = True
        channel.release("hold")
        if self.taking_off and self.mode == CopterMode.GUIDED:
            await self.stop_climb(channel)
        self.taking_off = False
        if not self.gps:
            logger.warning(
                "vehicle %d (ArduPilot, no GPS): no position hold without a position: landing",
                channel.index,
            )
            await self.set_mode(channel, CopterMode.LAND)
            return
        await self.set_mode(channel, CopterMode.BRAKE)

    async def stop_climb(self, channel: AutopilotChannel) -> None:
        """A zero velocity target in GUIDED (ends NAV_TAKEOFF's climb), `STOP_TIME` [s] to stop."""
        fields = {
            "time_boot_ms": 0, "coordinate_frame": 1, "type_mask": STOP_TYPE_MASK,
            "x": 0.0, "y": 0.0, "z": 0.0, "vx": 0.0, "vy": 0.0, "vz": 0.0,
            "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0, "yaw_rate": 0.0,
        }  # fmt: skip
        await channel.send_message("SET_POSITION_TARGET_LOCAL_NED", fields)
        await asyncio.sleep(STOP_TIME)

    async def land(self, channel: AutopilotChannel) -> None:
        self._ending = True
        channel.release("land")
        await self.set_mode(channel, CopterMode.LAND)

    def resumed(self) -> None:
        self._ending = False

    def released(self, channel: AutopilotChannel, reason: str) -> None:
        """Setpoints released in GUIDED by anything but the station's own hold or land (a
        stall): BRAKE at once, from this (maybe the watchdog's) thread. A vehicle its own
        failsafe took out of GUIDED is left alone."""
        if self._ending or self.mode not in (CopterMode.GUIDED, CopterMode.GUIDED_NOGPS):
            return
        hold = CopterMode.BRAKE if self.gps else CopterMode.LAND
        logger.warning(
            "vehicle %d (ArduPilot): setpoints released in %s (%s): %s, as it has no "
            "offboard-loss failsafe of its own",
            channel.index, self.mode_name(), reason, hold.name,
        )  # fmt: skip
        params = {f"param{k}": 0.0 for k in range(1, 8)}
        params.update(param1=float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), param2=float(hold))
        fields = {"command": MAV_CMD_DO_SET_MODE, "confirmation": 0, **params}
        channel.send_now("COMMAND_LONG", fields)
