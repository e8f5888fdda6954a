"""A fake ArduCopter behind `gcs.vehicles.autopilots.AutopilotChannel`, for the adapters' unit
tests.

It answers as ArduCopter 4.6.2 SITL did: DO_SET_MODE changes the HEARTBEAT's custom mode at
once, arming is refused in BRAKE ("BRAKE mode not armable"), NAV_TAKEOFF climbs (instantly
here) only armed in GUIDED, parameters read back what was written unless `frozen`. Every
command's parameters are checked finite (MAVSDK's NaN would crash SITL).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from gcs.exceptions import VehicleCommandError
from gcs.vehicles.autopilots import ArduPilot
from gcs.vehicles.autopilots.ardupilot_modes import CopterMode, EkfFlags
from gcs.vehicles.session import Telemetry

GPS_FLAGS = int(
    EkfFlags.ATTITUDE | EkfFlags.VELOCITY_HORIZ | EkfFlags.VELOCITY_VERT
    | EkfFlags.POS_HORIZ_REL | EkfFlags.POS_HORIZ_ABS | EkfFlags.POS_VERT_ABS
)  # fmt: skip
"""EKF_STATUS_REPORT flags of ArduCopter SITL using GPS (831 seen, with the predicted ones)."""
NO_GPS_FLAGS = int(EkfFlags.ATTITUDE | EkfFlags.VELOCITY_VERT | EkfFlags.CONST_POS_MODE)
"""Before GPS: attitude, vertical velocity, constant-position mode."""


FLOAT_PARAMETERS = ("MOT_THST_HOVER", "MOT_THST_EXPO", "GUID_TIMEOUT", "FS_GCS_TIMEOUT")


class FakeArduCopter:
    """One ArduCopter as its adapter sees it.

    Args:
        adapter: The adapter under test (fed the fake's HEARTBEAT and EKF status).
        mode: Its mode at first.
        armed: Armed at first (then in the air).
        frozen: Parameters whose writes are ignored (they read back the old value).
        climbs: NAV_TAKEOFF makes it climb (else it stays on the ground, armed).
    """

    def __init__(
        self,
        adapter: ArduPilot,
        mode: CopterMode = CopterMode.STABILIZE,
        armed: bool = False,
        frozen: Sequence[str] = (),
        climbs: bool = True,
    ) -> None:
        self.index = 0
        self.station_system_id = 245
        self.adapter = adapter
        self.telemetry = Telemetry()
        self.mode = int(mode)
        self.armed = armed
        self.frozen = set(frozen)
        self.climbs = climbs
        self.params: dict[str, float] = {
            "GUID_OPTIONS": 0.0, "ATC_ANGLE_BOOST": 1.0, "MOT_THST_HOVER": 0.38,
            "MOT_THST_EXPO": 0.65, "GUID_TIMEOUT": 3.0, "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0,
            "SYSID_MYGCS": 255.0,
        }  # fmt: skip
        self.commands: list[tuple[int, tuple[float, ...]]] = []
        self.modes: list[str] = []  # every mode it was switched to, in order
        self.released: list[str] = []
        self.mavsdk_actions: list[str] = []
        self.messages: list[tuple[str, dict[str, object]]] = []
        self.sent_now: list[tuple[str, dict[str, object]]] = []
        tel = self.telemetry
        tel.position_ned = np.zeros(3)
        tel.velocity_ned = np.zeros(3)
        tel.global_position = (47.4, 8.5, 488.0)
        tel.samples = 1
        tel.landed_state = "IN_AIR" if armed else "ON_GROUND"
        self.heartbeat()
        self.ekf(GPS_FLAGS)

    def clock(self) -> float:
        return time.monotonic()

    def heartbeat(self) -> None:
        self.telemetry.armed = self.armed
        base_mode = 1 | (128 if self.armed else 0)
        self.adapter.observe(
            "HEARTBEAT", {"custom_mode": self.mode, "base_mode": base_mode}, self.telemetry
        )

    def ekf(self, flags: int) -> None:
        self.adapter.observe("EKF_STATUS_REPORT", {"flags": flags}, self.telemetry)

    def say(self, text: str) -> None:
        self.adapter.observe("STATUSTEXT", {"text": text, "severity": 3}, self.telemetry)

    # --- the channel -----------------------------------------------------------------------

    async def command(self, name: str, command: int, params: Sequence[float]) -> None:
        p = tuple(float(x) for x in params) + (0.0,) * (7 - len(params))
        assert len(p) == 7 and all(math.isfinite(x) for x in p), (name, params)
        self.commands.append((command, p))
        if command == 176:  # DO_SET_MODE
            self.mode = int(p[1])
            self.modes.append(CopterMode(self.mode).name)
        elif command == 400:  # ARM_DISARM
            if self.mode == CopterMode.BRAKE:
                self.say("Arm: BRAKE mode not armable")
                raise VehicleCommandError(self.index, name, "COMMAND_ACK result 4")
            self.armed = p[0] == 1.0
        elif command == 22:  # NAV_TAKEOFF
            if not self.armed or self.mode != CopterMode.GUIDED:
                raise VehicleCommandError(self.index, name, "COMMAND_ACK result 4")
            if self.climbs:
                self.telemetry.position_ned = np.array([0.0, 0.0, -p[6]])
                self.telemetry.landed_state = "IN_AIR"
        self.heartbeat()

    async def send_message(self, message: str, fields: dict[str, object]) -> None:
        self.messages.append((message, fields))
        if message == "SET_POSITION_TARGET_LOCAL_NED":
            self.telemetry.velocity_ned = np.zeros(3)  # stopped

    async def mavsdk(self, action: str) -> None:
        self.mavsdk_actions.append(action)

    async def get_param(self, name: str, integer: bool = True) -> float:
        if name not in self.params:
            raise VehicleCommandError(self.index, f"read {name}", "no such parameter")
        if integer != (name not in FLOAT_PARAMETERS):
            raise VehicleCommandError(self.index, f"read {name}", "Wrong type")  # as MAVSDK
        return self.params[name]

    async def set_param(self, name: str, value: float, integer: bool = True) -> None:
        if name not in self.frozen:
            self.params[name] = float(value)

    def release(self, reason: str) -> None:
        self.released.append(reason)
        self.adapter.released(self, reason)

    def send_now(self, message: str, fields: dict[str, object]) -> None:
        self.sent_now.append((message, fields))
        if message == "COMMAND_LONG" and fields["command"] == 176:
            self.mode = int(fields["param2"])  # type: ignore[call-overload]
            self.modes.append(CopterMode(self.mode).name)
            self.heartbeat()
