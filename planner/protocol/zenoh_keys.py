"""The fleet's zenoh key expressions: one function per key, the only place their shape is written.

Key expressions (all under ``swarm-gcs/<fleet>/``; payloads in planner/protocol/wire.py's format
(request, plans) and wire_messages.py's (the ADMM messages)):

    request                         the station's ReplanRequest (with the planner settings
                                    and the round's time budget); station puts, agents subscribe
    plan/<drone>                    drone's plan of a round; its agent puts, the station subscribes
    admm/<sender>/<kind>/to/<r1>/.../<rk>
                                    an ADMM message (hello, trajectory, final) from agent
                                    <sender> to the agents r1 < ... < rk, or (copies) its
                                    Copies of one exchange, a row per receiver; the agent of
                                    drone j subscribes to admm/*/*/to/**/<j>/**
    alive/agent/<drone>             liveliness token of the agent of <drone> (while its
                                    process lives); the station subscribes with history
    goal/<drone>                    a goal change (gcs/station/operator/goals.py, JSON)
    onboard/state/<drone>           with onboard execution (gcs/onboard): the state, flown
                                    plan and health of <drone>, put by its companion each
                                    round (gcs/onboard/messages.py)
    onboard/mission                 the station's mission order: the flight's start time and
                                    its mode (fly, hold, land), put again every second
    alive/station                   liveliness token of the supervising station
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from planner.exceptions import TransportError

KEY_PREFIX = "swarm-gcs"

def fleet_key(fleet: str, *parts: object) -> str:
    """``swarm-gcs/<fleet>/<part>/...``."""
    if not fleet or any(c in fleet for c in "/*?$#"):
        raise TransportError(
            f"fleet name {fleet!r} cannot be a zenoh key part: use letters, digits, '-', '_'"
        )
    return "/".join([KEY_PREFIX, fleet, *(str(p) for p in parts)])


def request_key(fleet: str) -> str:
    return fleet_key(fleet, "request")


def plan_key(fleet: str, drone: int | str = "*") -> str:
    return fleet_key(fleet, "plan", drone)


def admm_key(fleet: str, sender: int | str, kind: str, receivers: Iterable[int | str]) -> str:
    """``admm/<sender>/<kind>/to/<r1>/.../<rk>``: a message of `sender` to `receivers`."""
    return fleet_key(fleet, "admm", sender, kind, "to", *receivers)


def admm_subscription(fleet: str, receiver: int | str) -> str:
    """``admm/*/*/to/**/<receiver>/**``: every ADMM message addressed to `receiver`."""
    return fleet_key(fleet, "admm", "*", "*", "to", "**", receiver, "**")


def alive_key(fleet: str, drone: int | str = "*") -> str:
    return fleet_key(fleet, "alive", "agent", drone)


def state_key(fleet: str, drone: int | str = "*") -> str:
    """``onboard/state/<drone>``: a companion's report of its drone (onboard execution)."""
    return fleet_key(fleet, "onboard", "state", drone)


def mission_key(fleet: str) -> str:
    """``onboard/mission``: the supervising station's order to the companions."""
    return fleet_key(fleet, "onboard", "mission")


def station_alive_key(fleet: str) -> str:
    """``alive/station``: held by the supervising station while it lives."""
    return fleet_key(fleet, "alive", "station")


def drone_of(key: str) -> int | None:
    """The last part of `key` as a drone index (None when it is not one)."""
    last = key.rsplit("/", 1)[-1]
    return int(last) if last.isdigit() else None


def liveliness_change(sample: Any) -> tuple[int | None, bool]:
    """The drone of a liveliness sample's key (None: not a drone's) and whether its token
    appeared (True) or went (False)."""
    import zenoh

    return drone_of(str(sample.key_expr)), sample.kind == zenoh.SampleKind.PUT
