"""The scripted events of `swarm-gcs sim`: played in time order against fakes of the station
and the fleet, and the HOLD command another GCS sends, decoded by pymavlink."""

from __future__ import annotations

import socket

import numpy as np
import numpy.typing as npt
from pymavlink.dialects.v20 import common as mavlink2

from gcs.simflight.events import (
    OTHER_GCS_SYSTEM_ID,
    PX4_MAIN_AUTO,
    PX4_SUB_AUTO_LOITER,
    EventLog,
    Kill,
    SetGoal,
    SwitchToHold,
    hold_command,
    run_events,
)


class FakeStation:
    """A station whose clock is already past every event: nothing waits."""

    def __init__(self, now: float, calls: list[str]) -> None:
        self.now = now
        self.calls = calls
        self.goals: list[tuple[int, tuple[float, ...]]] = []

    def time(self) -> float:
        return self.now

    def set_goal(self, i: int, goal: npt.ArrayLike) -> None:
        self.calls.append(f"goal {i}")
        self.goals.append((i, tuple(np.asarray(goal, float))))


class FakeFleet:
    def __init__(self, address: tuple[str, int], calls: list[str]) -> None:
        self.calls = calls
        self.killed: list[int] = []
        self._address = address

    def kill(self, i: int) -> None:
        self.calls.append(f"kill {i}")
        self.killed.append(i)

    def address(self, i: int) -> tuple[str, int]:
        self.calls.append(f"hold {i}")
        return self._address


def test_hold_command_is_px4_hold_from_another_gcs() -> None:
    parser = mavlink2.MAVLink(None)
    (msg,) = parser.parse_buffer(hold_command(3))
    assert msg.get_type() == "COMMAND_LONG"
    assert msg.get_srcSystem() == OTHER_GCS_SYSTEM_ID
    assert (msg.target_system, msg.command) == (3, mavlink2.MAV_CMD_DO_SET_MODE)
    assert msg.param1 == mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert (msg.param2, msg.param3) == (PX4_MAIN_AUTO, PX4_SUB_AUTO_LOITER)


async def test_events_play_in_time_order_and_are_logged() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        vehicle.settimeout(2.0)
        calls: list[str] = []
        station = FakeStation(9.0, calls)
        fleet = FakeFleet(vehicle.getsockname(), calls)
        log = EventLog()
        events = [SwitchToHold(5.0, 1), SetGoal(2.0, 0, (1.0, 2.0, 3.0)), Kill(1.0, 2)]
        await run_events(station, fleet, events, log)
        data, _ = vehicle.recvfrom(2048)
    assert calls == ["kill 2", "goal 0", "hold 1"]  # by event time, not list order
    assert fleet.killed == [2]
    assert station.goals == [(0, (1.0, 2.0, 3.0))]
    assert log.killed == {2: 9.0} and log.switched == {1: 9.0}
    assert log.goals == [(9.0, 0, (1.0, 2.0, 3.0))]
    assert data == hold_command(2)  # vehicle 1 is MAVLink system 2
