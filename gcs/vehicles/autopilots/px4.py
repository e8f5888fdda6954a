"""PX4: MAVSDK's actions fit it as they are (OFFBOARD, HOLD, TAKEOFF; thrust normalised).

Its takeoff (TAKEOFF then HOLD, measured against home) stays in
`gcs.vehicles.link.VehicleLink.takeoff`, which PX4 SITL shaped.

Its own failsafe, made known and bounded: when setpoints stop for COM_OF_LOSS_T, PX4 takes
its offboard-loss action COM_OBL_RC_ACT (one parameter for with and without RC since PX4
1.14: the old no-RC twin COM_OBL_ACT is gone; the default 0, Position mode, needs RC and fell
back to RTL in SITL). The station sets Hold (5), whose braking is PX4's jerk-limited approach
to the stop point v (v / (2 MPC_ACC_HOR) + 0.6) ahead, with MPC_JERK_AUTO and the vertical
MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX (see `sim.autopilot.braking` for the same model); it reads
these back and requires at least the values its braking envelope was measured with
(`gcs.vehicles.autopilots.braking`). A datalink-loss action (NAV_DLL_ACT) other than none or
Hold would fly the vehicle away from where it braked after COM_DL_LOSS_T: Hold is set.
"""

from __future__ import annotations

import logging
from typing import Any

from gcs.exceptions import VehicleCommandError
from gcs.vehicles.autopilots.base import Autopilot, AutopilotChannel
from gcs.vehicles.autopilots.braking import PX4_SITL, SIMULATOR, FailsafeBraking
from gcs.vehicles.autopilots.parameters import RequiredParameter, ensure

logger = logging.getLogger(__name__)

OFFBOARD_LOSS_TIMEOUT = 0.5
"""[s] COM_OF_LOSS_T the station sets at most (PX4's default is 1 s)."""
HOLD = 5
"""COM_OBL_RC_ACT and NAV_DLL_ACT: Hold mode."""
SIMULATOR_VERSION = b"swarmsim"
"""AUTOPILOT_VERSION.flight_custom_version of our simulator (PX4 puts its git hash there)."""
AUTOPILOT_VERSION = 148
VERSION_WAIT = 2.0
"""[s] for the AUTOPILOT_VERSION asked for."""

REQUIRED_PARAMETERS = (
    RequiredParameter(
        "COM_OF_LOSS_T", OFFBOARD_LOSS_TIMEOUT, 0,
        f"a value of at most {OFFBOARD_LOSS_TIMEOUT:g} s",
        "a lost station's last attitude is flown this long before PX4's failsafe brakes (the "
        "braking envelope's delay)",
        at_most=True, integer=False,
    ),
    RequiredParameter(
        "COM_OBL_RC_ACT", HOLD, 0, "the value 5 (Hold)",
        "offboard loss must brake: Hold does; the default Position mode needs RC and falls "
        "back to RTL, which flies through the fleet",
    ),
    RequiredParameter(
        "NAV_DLL_ACT", 1, 0, "0 (none) or 1 (Hold)",
        "after a long radio loss (COM_DL_LOSS_T) any other action flies the vehicle away from "
        "where it braked", allowed=(0,),
    ),
    RequiredParameter(
        "MPC_ACC_HOR", 3.0, 0, "at least 3 m/s^2",
        "Hold brakes with it: the braking envelope was measured at 3", at_least=True,
        integer=False,
    ),
    RequiredParameter(
        "MPC_JERK_AUTO", 4.0, 0, "at least 4 m/s^3",
        "Hold's braking ramps up at it: the braking envelope was measured at 4", at_least=True,
        integer=False,
    ),
    RequiredParameter(
        "MPC_ACC_UP_MAX", 4.0, 0, "at least 4 m/s^2",
        "Hold brakes a descent with it: the braking envelope was measured at 4", at_least=True,
        integer=False,
    ),
    RequiredParameter(
        "MPC_ACC_DOWN_MAX", 3.0, 0, "at least 3 m/s^2",
        "Hold brakes a climb with it: the braking envelope was measured at 3", at_least=True,
        integer=False,
    ),
)  # fmt: skip


class PX4(Autopilot):
    """PX4 (HEARTBEAT autopilot MAV_AUTOPILOT_PX4); also our simulator, which imitates it and
    says so in AUTOPILOT_VERSION (it gets its own measured braking envelope)."""

    name = "PX4"

    def __init__(self, gps: bool = True, hover_thrust: float = 0.5) -> None:
        super().__init__(gps, hover_thrust)
        self.version: bytes | None = None
        self.braking: FailsafeBraking | None = PX4_SITL

    def read_version(self, fields: dict[str, Any]) -> None:
        """AUTOPILOT_VERSION's flight_custom_version (8 bytes)."""
        raw = fields.get("flight_custom_version", [])
        try:
            self.version = bytes(int(b) & 0xFF for b in raw)
        except (TypeError, ValueError):  # not the 8 bytes MAVLink defines: not ours
            self.version = b""

    async def configure(self, channel: AutopilotChannel) -> None:
        """The offboard-loss failsafe set to brake (COM_OF_LOSS_T, COM_OBL_RC_ACT, NAV_DLL_ACT)
        with the limits its envelope was measured at, read back; the envelope by the vehicle.

        Raises:
            AutopilotParameterError: a parameter could not be set as needed (named).
        """
        values = await ensure(channel, REQUIRED_PARAMETERS, self.name)
        self.loss_timeout = values["COM_OF_LOSS_T"]
        if self.version is None:
            try:
                self.read_version(
                    await channel.fetch_message("AUTOPILOT_VERSION", AUTOPILOT_VERSION,
                                                VERSION_WAIT)
                )
            except VehicleCommandError as e:  # an old PX4 that does not answer: it is PX4
                logger.debug("vehicle %d: AUTOPILOT_VERSION not answered: %s", channel.index, e)
        simulator = self.version is not None and self.version.startswith(SIMULATOR_VERSION)
        self.braking = SIMULATOR if simulator else PX4_SITL
        logger.info("vehicle %d (%s): offboard loss brakes in Hold; braking envelope %s",
                    channel.index, "our simulator" if simulator else "PX4", self.braking)
