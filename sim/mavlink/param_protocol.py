"""The MAVLink parameter protocol of one vehicle: PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET.

Each parameter is bound to a :class:`sim.params.VehicleParams` field (PX4 names where PX4 has
one, SIM_* otherwise), so a PARAM_SET changes the physics and the controller in flight. Values
are REAL32 except MAV_SYS_ID, an INT32 as in PX4, sent byte-wise in the float field
(MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, which the vehicle announces); every PARAM_SET
is answered with the value now in force, as PX4 does, whether it was taken or refused.
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, replace
from typing import Any

from sim.autopilot.firmware import Firmware
from sim.autopilot.rejections import MessageRejected
from sim.exceptions import ParamsError
from sim.link import Address, MavlinkLink
from sim.link import mavlink as M

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of the parameter protocol, bound to a :class:`VehicleParams` field.

    Attributes:
        name: MAVLink parameter id (at most 16 characters).
        field: The VehicleParams field it reads and writes, or None for read-only values.
        scale: Parameter value = field value * scale (e.g. rad -> deg).
        read_only_value: Value of a read-only parameter.
        param_type: MAV_PARAM_TYPE_REAL32, or MAV_PARAM_TYPE_INT32 (sent byte-wise).
    """

    name: str
    field: str | None
    scale: float = 1.0
    read_only_value: float = 0.0
    param_type: int = M.MAV_PARAM_TYPE_REAL32


def bytewise(value: float, param_type: int) -> float:
    """`value` as the param_value float field carries it: an INT32's four bytes read as a
    float (PX4's byte-wise encoding), a REAL32 as it is."""
    if param_type == M.MAV_PARAM_TYPE_INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return value


def unbytewise(raw: float) -> int:
    """An INT32 parameter from the float field that carries its four bytes (`bytewise`)."""
    return int(struct.unpack("<i", struct.pack("<f", raw))[0])


PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("MPC_THR_HOVER", "hover_thrust"),
    ParamSpec("SIM_MASS", "mass"),
    ParamSpec("SIM_ATT_TAU", "attitude_tau"),
    ParamSpec("SIM_THR_TAU", "thrust_tau"),
    ParamSpec("SIM_DRAG", "drag"),
    ParamSpec("SIM_GUST_STD", "gust_std"),
    ParamSpec("MPC_TILTMAX_AIR", "max_tilt", scale=180.0 / math.pi),
    ParamSpec("COM_OF_LOSS_T", "offboard_timeout"),
    ParamSpec("COM_OBL_RC_ACT", "offboard_loss_action", param_type=M.MAV_PARAM_TYPE_INT32),
    ParamSpec("MPC_ACC_HOR", "hold_acc_hor"),
    ParamSpec("MPC_JERK_AUTO", "hold_jerk"),
    ParamSpec("MPC_ACC_UP_MAX", "hold_acc_up"),
    ParamSpec("MPC_ACC_DOWN_MAX", "hold_acc_down"),
    ParamSpec("MIS_TAKEOFF_ALT", "takeoff_altitude"),
    ParamSpec("MAV_SYS_ID", None, param_type=M.MAV_PARAM_TYPE_INT32),
    # no datalink-loss action: PX4's NAV_DLL_ACT 0 ("disabled"), which a station may check
    ParamSpec("NAV_DLL_ACT", None, param_type=M.MAV_PARAM_TYPE_INT32),
)
"""Every parameter, in PARAM_VALUE index order."""


def param_name(raw: Any) -> str:
    """A param_id as text: bytes decoded, cut at the first NUL (ids of 16 characters have none)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return str(raw).split("\x00", 1)[0]


def find_param(name: str) -> int | None:
    """Index of parameter ``name`` in :data:`PARAMS`, or None."""
    for index, spec in enumerate(PARAMS):
        if spec.name == name:
            return index
    return None


class ParameterProtocol:
    """Answers the parameter messages of one vehicle.

    Args:
        sysid: MAVLink system id (the value of MAV_SYS_ID), for the logs too.
        link: Where PARAM_VALUEs are sent.
        firmware: Holds the parameters in force and takes new ones.
    """

    def __init__(self, sysid: int, link: MavlinkLink, firmware: Firmware) -> None:
        self.sysid = sysid
        self.link = link
        self.firmware = firmware

    def value(self, spec: ParamSpec) -> float:
        """The parameter's value now, in its MAVLink units."""
        if spec.field is None:
            return float(self.sysid) if spec.name == "MAV_SYS_ID" else spec.read_only_value
        return float(getattr(self.firmware.params, spec.field)) * spec.scale

    def _send(self, index: int, addr: Address) -> None:
        spec = PARAMS[index]
        self.link.send(
            self.link.encoder.param_value_encode(
                spec.name.encode(),
                bytewise(self.value(spec), spec.param_type),
                spec.param_type,
                len(PARAMS),
                index,
            ),
            extra=addr,
        )

    def on_request_list(self, msg: Any, addr: Address) -> None:
        """PARAM_REQUEST_LIST: every parameter, in index order."""
        for index in range(len(PARAMS)):
            self._send(index, addr)

    def on_request_read(self, msg: Any, addr: Address) -> None:
        """PARAM_REQUEST_READ, by index or (index -1) by name."""
        index = int(msg.param_index)
        if index < 0:
            found = find_param(param_name(msg.param_id))
            if found is None:
                raise MessageRejected(f"unknown parameter {param_name(msg.param_id)!r}")
            index = found
        if index >= len(PARAMS):
            raise MessageRejected(f"parameter index {index} >= {len(PARAMS)}")
        self._send(index, addr)

    def on_set(self, msg: Any, addr: Address) -> None:
        """PARAM_SET: take the value if VehicleParams accepts it, then echo what is in force."""
        name = param_name(msg.param_id)
        index = find_param(name)
        if index is None:
            raise MessageRejected(f"unknown parameter {name!r}")
        spec = PARAMS[index]
        value: float = float(msg.param_value)
        try:
            if spec.field is None:
                raise ParamsError(name, value, "nothing: the parameter is read-only")
            if int(msg.param_type) != spec.param_type:
                kind = "INT32" if spec.param_type == M.MAV_PARAM_TYPE_INT32 else "REAL32"
                raise ParamsError(name, value, f"param_type MAV_PARAM_TYPE_{kind}")
            if spec.param_type == M.MAV_PARAM_TYPE_INT32:
                value = unbytewise(value)
            if not math.isfinite(value):
                raise ParamsError(name, value, "a finite number")
            field_value: Any = (
                int(value) if spec.param_type == M.MAV_PARAM_TYPE_INT32 else value / spec.scale
            )
            changes: dict[str, Any] = {spec.field: field_value}
            new = replace(self.firmware.params, **changes)
        except (ParamsError, TypeError) as e:
            self._send(index, addr)  # the refused value is answered with the one in force
            raise MessageRejected(str(e)) from e
        logger.info("sysid %s: param %s = %s", self.sysid, name, value)
        self.firmware.set_params(new)
        self._send(index, addr)
