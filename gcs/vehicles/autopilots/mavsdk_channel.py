"""The MAVSDK side of `AutopilotChannel`: the autopilot learnt from the HEARTBEAT, explicit
COMMAND_LONGs and parameters, through MAVSDK's MavlinkDirect and Param plugins.

`gcs.vehicles.link.VehicleLink` owns the plugins and implements the channel with these functions, so
the link keeps only its wiring.
"""

from __future__ import annotations

import asyncio
import json
import logging
from collections.abc import Callable, Sequence
from typing import Any

from gcs.exceptions import VehicleCommandError
from gcs.vehicles.autopilots import Autopilot, autopilot_for, finite_params, kind_of_heartbeat
from gcs.vehicles.session import Telemetry

logger = logging.getLogger(__name__)

COMMAND_TIMEOUT = 5.0
"""[s] for a command's COMMAND_ACK or a parameter's PARAM_VALUE."""
MAVSDK_AGREE_TIMEOUT = 3.0
"""[s] to wait for MAVSDK to name the autopilot as its HEARTBEAT does."""
STATION_COMPONENT_ID = 190
"""MAV_COMP_ID_MISSIONPLANNER: the component id of the station's explicit commands."""
MAV_CMD_REQUEST_MESSAGE = 512


async def learn_autopilot(
    direct: Any,
    system: Any,
    system_id: int,
    index: int,
    gps: bool,
    hover_thrust: float,
    telemetry: Telemetry,
    timeout: float,
) -> Autopilot:
    """The adapter for the autopilot the vehicle's HEARTBEAT names (read here from MavlinkDirect:
    MAVSDK's `autopilot_type` was once seen GENERIC for ArduPilot SITL); then, briefly, until
    MAVSDK agrees, since its own requests (telemetry rates on subscribing) fill unused
    parameters with NaN until it does. The adapter is handed that HEARTBEAT.

    Raises:
        TimeoutError: no HEARTBEAT naming an autopilot within `timeout` [s].
    """

    async def first_heartbeat() -> tuple[str, dict[str, Any]]:
        heartbeats = direct.subscribe_message("HEARTBEAT")
        try:
            async for message in heartbeats:
                if message.system_id == system_id:
                    fields = json.loads(message.fields_json)
                    kind = kind_of_heartbeat(int(fields["autopilot"]))
                    if kind is not None:
                        return kind, fields
        finally:
            await heartbeats.aclose()
        raise AssertionError("unreachable: MAVSDK's subscription does not end")

    kind, fields = await asyncio.wait_for(first_heartbeat(), timeout)
    autopilot = autopilot_for(kind, index, gps, hover_thrust)
    deadline = asyncio.get_running_loop().time() + MAVSDK_AGREE_TIMEOUT
    while (mavsdk_kind := (await system.autopilot_type()).name) != kind:
        if asyncio.get_running_loop().time() > deadline:
            logger.warning(
                "vehicle %d: its HEARTBEAT says %s, MAVSDK still takes it for %s: MAVSDK's own "
                "requests may carry NaN parameters",
                index, kind, mavsdk_kind,
            )  # fmt: skip
            break
        await asyncio.sleep(0.05)
    if "HEARTBEAT" in autopilot.messages:
        autopilot.observe("HEARTBEAT", fields, telemetry)
    logger.info("vehicle %d: autopilot %s (%s)", index, autopilot.name, kind)
    return autopilot


def message_observer(
    autopilot: Autopilot, system_id: int, message: str, telemetry: Telemetry
) -> Callable[[Any], None]:
    """A store for the link's telemetry tasks: hands `autopilot` each `message` of the vehicle
    (its JSON fields decoded)."""

    def observe(data: Any) -> None:
        if data.system_id == system_id:
            autopilot.observe(message, json.loads(data.fields_json), telemetry)

    return observe


async def send_command(
    direct: Any, system_id: int, index: int, name: str, command: int, params: Sequence[float]
) -> None:
    """COMMAND_LONG `command` with all 7 `params` given (never NaN); waits for an accepting
    COMMAND_ACK.

    Raises:
        VehicleCommandError: refused, or no answer within `COMMAND_TIMEOUT`.
    """
    from mavsdk.plugins.mavlink_direct import MavlinkMessage

    p = finite_params(name, params)
    fields: dict[str, Any] = {"target_system": system_id, "target_component": 1}
    fields.update({f"param{k + 1}": v for k, v in enumerate(p)}, command=command, confirmation=0)
    message = MavlinkMessage(
        "COMMAND_LONG", 0, STATION_COMPONENT_ID, system_id, 1, json.dumps(fields)
    )
    try:
        ack = await asyncio.wait_for(direct.send_command(message), COMMAND_TIMEOUT)
    except TimeoutError as e:
        raise VehicleCommandError(index, name, f"no answer within {COMMAND_TIMEOUT:g} s") from e
    except Exception as e:
        raise VehicleCommandError(index, name, str(e)) from e
    result = json.loads(ack.fields_json or "{}").get("result")
    if result != 0:
        raise VehicleCommandError(
            index, name, f"COMMAND_ACK result {result} (MAV_RESULT; 0 is accepted)"
        )


async def send_message(
    direct: Any, system_id: int, index: int, message: str, fields: dict[str, Any]
) -> None:
    """One MAVLink `message` to the autopilot (`fields` without the target, which is added).

    Raises:
        VehicleCommandError: MAVSDK could not send it.
    """
    from mavsdk.plugins.mavlink_direct import MavlinkMessage

    full = {**fields, "target_system": system_id, "target_component": 1}
    try:
        await asyncio.wait_for(
            direct.send_message(
                MavlinkMessage(message, 0, STATION_COMPONENT_ID, system_id, 1, json.dumps(full))
            ),
            COMMAND_TIMEOUT,
        )
    except Exception as e:
        raise VehicleCommandError(index, message, str(e) or repr(e)) from e


def send_message_now(
    direct: Any, system_id: int, index: int, message: str, fields: dict[str, Any],
    targeted: bool = True,
) -> None:
    """One MAVLink `message` at once through MavlinkDirect's ctypes plugin (no event loop: the
    loop watchdog's thread may call it while the loop is stalled); errors are logged.
    `targeted`: the message has target fields (HEARTBEAT has none)."""
    from mavsdk.plugins.mavlink_direct import MavlinkMessage

    full = {**fields, "target_system": system_id, "target_component": 1} if targeted else fields
    try:
        direct._plugin.send_message(
            MavlinkMessage(message, 0, STATION_COMPONENT_ID, system_id, 1, json.dumps(full))
        )
    except Exception as e:
        logger.error("vehicle %d: could not send %s: %s", index, message, e)


def send_gcs_heartbeat(direct: Any, system_id: int, index: int) -> None:
    """A ground station's HEARTBEAT (MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, active) at once."""
    send_message_now(
        direct, system_id, index, "HEARTBEAT",
        {"type": 6, "autopilot": 8, "base_mode": 0, "custom_mode": 0, "system_status": 4,
         "mavlink_version": 3},
        targeted=False,
    )  # fmt: skip


async def fetch_message(
    direct: Any, system_id: int, index: int, message: str, message_id: int, timeout: float,
    command: Any,
) -> dict[str, Any]:
    """One `message` asked for with MAV_CMD_REQUEST_MESSAGE (`command`, the link's
    COMMAND_LONG) and read from a subscription opened for it and closed after.

    Raises:
        VehicleCommandError: not answered within `timeout` [s].
    """
    stream = direct.subscribe_message(message)

    async def first() -> dict[str, Any]:
        async for data in stream:
            if data.system_id == system_id:
                fields: dict[str, Any] = json.loads(data.fields_json)
                return fields
        raise AssertionError("unreachable: MAVSDK's subscription does not end")

    try:
        waiting = asyncio.ensure_future(first())
        await command(f"request {message}", MAV_CMD_REQUEST_MESSAGE, (message_id,))
        return await asyncio.wait_for(waiting, timeout)
    except TimeoutError as e:
        raise VehicleCommandError(index, f"request {message}", f"no answer in {timeout:g} s") from e
    finally:
        if not waiting.done():
            waiting.cancel()
        await stream.aclose()


async def read_param(param: Any, index: int, name: str, integer: bool) -> float:
    """An integer (else float) parameter's value (MAVSDK refuses the other type).

    Raises:
        VehicleCommandError: not answered, or not of that type.
    """
    call = param.get_param_int(name) if integer else param.get_param_float(name)
    try:
        return float(await asyncio.wait_for(call, COMMAND_TIMEOUT))
    except Exception as e:
        raise VehicleCommandError(index, f"read {name}", str(e) or repr(e)) from e


async def write_param(param: Any, index: int, name: str, value: float, integer: bool) -> None:
    """Write an integer (int(value)) or float parameter.

    Raises:
        VehicleCommandError: refused.
    """
    call = (
        param.set_param_int(name, int(value)) if integer else param.set_param_float(name, value)
    )
    try:
        await asyncio.wait_for(call, COMMAND_TIMEOUT)
    except Exception as e:
        raise VehicleCommandError(index, f"set {name}", str(e) or repr(e)) from e
