"""MAVLink commands (COMMAND_LONG, COMMAND_INT and the older SET_MODE), each answered with an ACK.

A handler reads its seven parameters, asks the firmware (:class:`sim.autopilot.firmware.Firmware`)
or the telemetry table (:class:`sim.mavlink.telemetry.Telemetry`) to act, and either returns
(ACCEPTED) or raises :class:`sim.autopilot.rejections.CommandRejected` with the result PX4 would
give. Unknown commands are answered UNSUPPORTED.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from sim.autopilot.firmware import Firmware
from sim.autopilot.modes import mode_from_px4
from sim.autopilot.rejections import CommandRejected
from sim.link import Address, MavlinkLink
from sim.link import mavlink as M
from sim.mavlink.telemetry import DEFAULT_PERIODS, MIN_STREAM_INTERVAL, Telemetry

logger = logging.getLogger(__name__)

FORCE_MAGIC = 21196.0
"""MAV_CMD_COMPONENT_ARM_DISARM param2 that forces a disarm in flight (PX4)."""

RESULT_NAMES = {
    M.MAV_RESULT_ACCEPTED: "ACCEPTED",
    M.MAV_RESULT_TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
    M.MAV_RESULT_DENIED: "DENIED",
    M.MAV_RESULT_UNSUPPORTED: "UNSUPPORTED",
    M.MAV_RESULT_FAILED: "FAILED",
}

INFORMATIONAL = (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_SET_MESSAGE_INTERVAL)
"""Commands whose refusal is logged at INFO: GCSs probe for many messages we do not have."""


class Commands:
    """The command handlers of one vehicle.

    Args:
        sysid: MAVLink system id, for the logs.
        link: Where ACKs and replies are sent.
        firmware: Flight modes and arming.
        telemetry: The stream table (message intervals, requested messages).
    """

    def __init__(
        self, sysid: int, link: MavlinkLink, firmware: Firmware, telemetry: Telemetry
    ) -> None:
        self.sysid = sysid
        self.link = link
        self.firmware = firmware
        self.telemetry = telemetry

    def _ack(self, msg: Any, command: int, result: int, addr: Address, why: str = "") -> None:
        level = logging.WARNING
        if result == M.MAV_RESULT_ACCEPTED or command in INFORMATIONAL:
            level = logging.INFO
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

    def _run(self, msg: Any, command: int, params: list[float], addr: Address) -> None:
        handler = self._handlers.get(command)
        if handler is None:
            self._ack(msg, command, M.MAV_RESULT_UNSUPPORTED, addr, "unknown command")
            return
        try:
            handler(self, params, addr)
        except CommandRejected as e:
            self._ack(msg, command, e.result, addr, e.reason)
            return
        self._ack(msg, command, M.MAV_RESULT_ACCEPTED, addr)

    def on_command(self, msg: Any, addr: Address) -> None:
        """COMMAND_LONG or COMMAND_INT (x, y as given, z as param7)."""
        params = [msg.param1, msg.param2, msg.param3, msg.param4]
        if msg.get_type() == "COMMAND_INT":
            params += [float(msg.x), float(msg.y), msg.z]
        else:
            params += [msg.param5, msg.param6, msg.param7]
        self._run(msg, int(msg.command), params, addr)

    def on_set_mode(self, msg: Any, addr: Address) -> None:
        """SET_MODE (#11), the older way (pymavlink ``set_mode``); answered with an ACK too."""
        custom = int(msg.custom_mode)
        params = [float(msg.base_mode), float((custom >> 16) & 0xFF), float((custom >> 24) & 0xFF)]
        self._run(msg, M.MAV_CMD_DO_SET_MODE, params, addr)

    # handlers ----------------------------------------------------------------------------
    def _arm_disarm(self, params: list[float], addr: Address) -> None:
        arm, force = params[0], params[1]
        if arm not in (0.0, 1.0):
            raise CommandRejected(M.MAV_RESULT_DENIED, f"param1 {arm} is neither 0 nor 1")
        self.firmware.request_arm(arm == 1.0, force=force == FORCE_MAGIC)

    def _set_mode(self, params: list[float], addr: Address) -> None:
        base, main, sub = params[0], params[1], params[2]
        if not all(math.isfinite(v) for v in (base, main, sub)):
            raise CommandRejected(M.MAV_RESULT_DENIED, f"non-finite mode {params[:3]}")
        if not int(base) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, "only PX4 custom modes are flown")
        mode = mode_from_px4(int(main), int(sub))
        if mode is None:
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, f"PX4 mode {int(main)}/{int(sub)}")
        self.firmware.request_mode(mode)

    def _takeoff(self, params: list[float], addr: Address) -> None:
        self.firmware.request_takeoff(params[6])

    def _land(self, params: list[float], addr: Address) -> None:
        self.firmware.request_land()

    def _set_message_interval(self, params: list[float], addr: Address) -> None:
        msg_id, interval_us = params[0], params[1]
        if not (math.isfinite(msg_id) and math.isfinite(interval_us)):
            raise CommandRejected(M.MAV_RESULT_DENIED, f"non-finite {params[:2]}")
        mid = int(msg_id)
        if not self.telemetry.knows(mid) or mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, f"message {mid} cannot be streamed")
        if interval_us == -1:
            self.telemetry.set_stream(mid, 0.0)
        elif interval_us == 0:
            self.telemetry.set_stream(mid, DEFAULT_PERIODS.get(mid, 0.0))
        elif interval_us > 0:
            self.telemetry.set_stream(mid, max(MIN_STREAM_INTERVAL, interval_us * 1e-6))
        else:
            raise CommandRejected(M.MAV_RESULT_DENIED, f"interval {interval_us} us")

    def _get_message_interval(self, params: list[float], addr: Address) -> None:
        mid = int(params[0]) if math.isfinite(params[0]) else -1
        if not self.telemetry.knows(mid):
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, f"message {mid} unknown")
        period = self.telemetry.streams.get(mid, 0.0)
        interval = int(round(period * 1e6)) if period > 0 else -1
        self.link.send(self.link.encoder.message_interval_encode(mid, interval), extra=addr)

    def _request_message(self, params: list[float], addr: Address) -> None:
        mid = int(params[0]) if math.isfinite(params[0]) else -1
        if not self.telemetry.knows(mid):
            raise CommandRejected(M.MAV_RESULT_UNSUPPORTED, f"message {mid} unknown")
        self.link.send(self.telemetry.build(mid), extra=addr)

    def _capabilities(self, params: list[float], addr: Address) -> None:
        self.link.send(self.telemetry.autopilot_version(), extra=addr)

    _handlers: dict[int, Callable[[Commands, list[float], Address], None]] = {
        M.MAV_CMD_COMPONENT_ARM_DISARM: _arm_disarm,
        M.MAV_CMD_DO_SET_MODE: _set_mode,
        M.MAV_CMD_NAV_TAKEOFF: _takeoff,
        M.MAV_CMD_NAV_LAND: _land,
        M.MAV_CMD_SET_MESSAGE_INTERVAL: _set_message_interval,
        M.MAV_CMD_GET_MESSAGE_INTERVAL: _get_message_interval,
        M.MAV_CMD_REQUEST_MESSAGE: _request_message,
        M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: _capabilities,
    }
