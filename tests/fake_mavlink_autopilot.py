"""A scripted MAVLink autopilot over UDP (pymavlink), for the link's own protocol: what the
station sends (every COMMAND_LONG recorded), before and after which heartbeat.

It speaks like ArduCopter (`autopilot=3`: ARDUPILOTMEGA, parameters as float casts, modes by
DO_SET_MODE, arming refused in BRAKE, EKF_STATUS_REPORT) or like a PX4 (`autopilot=12`), in a
thread; `gps_at` [s after start] is when its EKF reports GPS in use.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import threading
import time
from dataclasses import dataclass, field

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

PARAM_TYPES = {
    "GUID_OPTIONS": 6, "ATC_ANGLE_BOOST": 2, "MOT_THST_HOVER": 9, "MOT_THST_EXPO": 9,
    "GUID_TIMEOUT": 9,
    "FS_GCS_ENABLE": 2, "FS_GCS_TIMEOUT": 9, "SYSID_MYGCS": 4,
    "COM_OF_LOSS_T": 9, "COM_OBL_RC_ACT": 6, "NAV_DLL_ACT": 6, "MPC_ACC_HOR": 9,
    "MPC_JERK_AUTO": 9, "MPC_ACC_UP_MAX": 9, "MPC_ACC_DOWN_MAX": 9,
}  # fmt: skip
"""MAV_PARAM_TYPE: INT32 (6), INT16 (4), INT8 (2), REAL32 (9); ArduCopter's, then PX4's."""
INT_TYPES = (2, 4, 6)


@dataclass
class Received:
    """A COMMAND_LONG the fake received: time [s after start], command, its 7 parameters."""

    t: float
    command: int
    params: tuple[float, ...]
    heartbeats_before: int = field(default=0)


class FakeAutopilot:
    def __init__(
        self, port: int, autopilot: int = 3, gps_at: float = 0.0, mode: int = 0
    ) -> None:
        self.port = port
        self.autopilot = autopilot
        self.gps_at = gps_at
        self.mode = mode
        self.armed = False
        self.params = {
            "GUID_OPTIONS": 0.0, "ATC_ANGLE_BOOST": 1.0, "MOT_THST_HOVER": 0.38,
            "MOT_THST_EXPO": 0.65, "GUID_TIMEOUT": 3.0, "FS_GCS_ENABLE": 0.0, "FS_GCS_TIMEOUT": 5.0,
            "SYSID_MYGCS": 255.0,
        } if autopilot == 3 else {
            "COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 0.0, "NAV_DLL_ACT": 0.0, "MPC_ACC_HOR": 3.0,
            "MPC_JERK_AUTO": 4.0, "MPC_ACC_UP_MAX": 4.0, "MPC_ACC_DOWN_MAX": 3.0,
        }  # fmt: skip
        self.received: list[Received] = []
        self.heartbeats = 0
        self.streams: dict[int, float] = {}
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 0))
        self._sock.settimeout(0.01)
        self._mav = mavlink.MAVLink(self, srcSystem=1, srcComponent=1)
        self._mav.robust_parsing = True
        self._stop = threading.Event()
        self._start = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="fake-autopilot", daemon=True)
        self._thread.start()

    def write(self, data: bytes) -> None:  # pymavlink's file interface
        self._sock.sendto(data, ("127.0.0.1", self.port))

    def _now(self) -> float:
        return time.monotonic() - self._start

    def _heartbeat(self) -> None:
        base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (128 if self.armed else 0)
        self._mav.heartbeat_send(2, self.autopilot, base, self.mode, 3)
        self.heartbeats += 1

    def _telemetry(self, now: float) -> None:
        boot = int(now * 1000)
        gps = now >= self.gps_at
        self._mav.local_position_ned_send(boot, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._mav.global_position_int_send(boot, 473977420, 85455940, 488100, 0, 0, 0, 0, 0)
        self._mav.extended_sys_state_send(0, 1)  # ON_GROUND
        flags = 1 | 2 | 4 | 8 | 16 | 32 if gps else 1 | 4 | 128
        self._mav.ekf_status_report_send(flags, 0.1, 0.1, 0.1, 0.1, 0.1)

    def _handle(self, msg: object) -> None:
        kind = msg.get_type()  # type: ignore[attr-defined]
        if kind == "COMMAND_LONG":
            p = tuple(getattr(msg, f"param{k}") for k in range(1, 8))
            command = msg.command  # type: ignore[attr-defined]
            self.received.append(Received(self._now(), command, p, self.heartbeats))
            result = 0
            if not all(math.isfinite(x) for x in p):
                result = 4  # ArduPilot SITL would have died here
            elif command == 511:
                self.streams[int(p[0])] = p[1]
            elif command == 176:
                self.mode = int(p[1])
                self._heartbeat()
            elif command == 400:
                if self.mode == 17:
                    result = 4  # "BRAKE mode not armable"
                else:
                    self.armed = p[0] == 1
                    self._heartbeat()
            self._mav.command_ack_send(command, result, 0, 0, 245, 190)
        elif kind in ("PARAM_REQUEST_READ", "PARAM_SET"):
            name = msg.param_id  # type: ignore[attr-defined]
            if name not in self.params:
                return
            bytewise = self.autopilot == 12 and PARAM_TYPES[name] in INT_TYPES  # PX4's ints
            if kind == "PARAM_SET":
                raw = float(msg.param_value)  # type: ignore[attr-defined]
                self.params[name] = (
                    float(struct.unpack("<i", struct.pack("<f", raw))[0]) if bytewise else raw
                )
            names = list(self.params)
            value = self.params[name]
            if bytewise:
                value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
            self._mav.param_value_send(
                name.encode(), value, PARAM_TYPES[name], len(names), names.index(name)
            )

    def _run(self) -> None:
        next_hb = next_tel = 0.0
        while not self._stop.is_set():
            now = self._now()
            if now >= next_hb:
                self._heartbeat()
                next_hb = now + 0.2
            if now >= next_tel:
                self._telemetry(now)
                next_tel = now + 0.05
            try:
                data = self._sock.recv(4096)
            except (TimeoutError, OSError):
                continue
            try:
                messages = self._mav.parse_buffer(data) or []
            except Exception:
                continue
            for msg in messages:
                self._handle(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._sock.close()
