"""Goal changes over zenoh for the daemon (`swarm-gcs serve`).

Key: ``swarm-gcs/<fleet name>/goal/<i>`` with a JSON payload ``[x, y, z]`` [m] in the fleet
frame (x north, y east, z up): drone i is sent there from the next replan. For example, with
the zenoh Python API::

    import json, zenoh
    cfg = zenoh.Config()
    cfg.insert_json5("connect/endpoints", '["tcp/127.0.0.1:7447"]')
    with zenoh.open(cfg) as session:
        session.put("swarm-gcs/lab/goal/2", json.dumps([1.0, 0.5, 2.0]))

A malformed key or payload is logged and dropped. The listener's zenoh settings come from
`[station]`-independent JSON5 pairs (`listen/endpoints`, `scouting/multicast/enabled`, ...);
multicast scouting is off unless asked for.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
from collections.abc import Callable, Mapping
from typing import Any

logger = logging.getLogger(__name__)

KEY_PREFIX = "swarm-gcs"


def goal_key(fleet: str, drone: int | str = "*") -> str:
    """The zenoh key of drone `drone`'s goal (a wildcard by default)."""
    return f"{KEY_PREFIX}/{fleet}/goal/{drone}"


def check_drone(drone: int, size: int) -> int:
    """`drone` when it is an index of a fleet of `size`; ValueError otherwise."""
    if not 0 <= drone < size:
        raise ValueError(f"drone {drone} is not in this fleet of {size}")
    return drone


def check_goal(value: object) -> tuple[float, float, float]:
    """A goal [m] from a decoded JSON value; ValueError unless it is [x, y, z] of finite
    numbers. The one check of a goal, whether it came over zenoh or from the console."""
    items: list[object] = value if isinstance(value, list) else []
    numbers = [c for c in items if isinstance(c, (int, float)) and not isinstance(c, bool)]
    if len(items) != 3 or len(numbers) != 3 or not all(math.isfinite(c) for c in numbers):
        raise ValueError("expected a JSON list [x, y, z] of finite numbers [m]")
    return float(numbers[0]), float(numbers[1]), float(numbers[2])


def apply_goal(
    on_goal: Callable[[int, tuple[float, float, float]], None],
    drone: int,
    goal: tuple[float, float, float],
) -> str | None:
    """Hand a checked goal to `on_goal` (the station's `set_goal`); the reason it was refused
    (logged), or None."""
    try:
        on_goal(drone, goal)
    except (ValueError, IndexError) as e:
        logger.warning("goal for drone %d refused: %s", drone, e)
        return str(e)
    return None


def parse_goal(key: str, payload: bytes, size: int) -> tuple[int, tuple[float, float, float]]:
    """(drone, goal) from a goal message.

    Raises:
        ValueError: saying what is wrong with the key or the payload.
    """
    last = key.rsplit("/", 1)[-1]
    if not last.isdigit():
        raise ValueError(f"key {key!r}: expected .../goal/<drone index>")
    try:
        drone = check_drone(int(last), size)
        value = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"key {key!r}: payload is not JSON ({e})") from e
    except ValueError as e:
        raise ValueError(f"key {key!r}: {e}") from e
    try:
        return drone, check_goal(value)
    except ValueError as e:
        raise ValueError(f"key {key!r}: {e}") from e


class GoalListener:
    """Subscribes to every goal key of a fleet and hands valid goals to `on_goal` on the loop.

    Args:
        fleet: Fleet name (the key's second part).
        size: Number of drones.
        on_goal: Called as on_goal(drone, (x, y, z)) on the event loop.
        zenoh_config: JSON5 settings for zenoh, e.g. {"listen/endpoints": '["tcp/0.0.0.0:7447"]'}.
    """

    def __init__(
        self,
        fleet: str,
        size: int,
        on_goal: Callable[[int, tuple[float, float, float]], None],
        zenoh_config: Mapping[str, str] | None = None,
    ) -> None:
        self.fleet = fleet
        self.size = size
        self.on_goal = on_goal
        self.zenoh_config = dict(zenoh_config or {})
        self.received = 0
        self.rejected = 0
        self._session: Any = None
        self._subscriber: Any = None
        self._loop: asyncio.AbstractEventLoop | None = None

    def start(self) -> None:
        import zenoh

        self._loop = asyncio.get_running_loop()
        cfg = zenoh.Config()
        settings = {"scouting/multicast/enabled": "false", **self.zenoh_config}
        for key, value in settings.items():
            cfg.insert_json5(key, value)
        self._session = zenoh.open(cfg)
        self._subscriber = self._session.declare_subscriber(goal_key(self.fleet), self._on_sample)
        logger.info("listening for goals on %s", goal_key(self.fleet))

    def _on_sample(self, sample: Any) -> None:  # zenoh's thread
        key = str(sample.key_expr)
        try:
            drone, goal = parse_goal(key, sample.payload.to_bytes(), self.size)
        except ValueError as e:
            self.rejected += 1
            logger.warning("goal dropped: %s", e)
            return
        self.received += 1
        loop = self._loop
        if loop is not None and not loop.is_closed():
            loop.call_soon_threadsafe(self._apply, drone, goal)

    def _apply(self, drone: int, goal: tuple[float, float, float]) -> None:
        if apply_goal(self.on_goal, drone, goal) is not None:
            self.rejected += 1

    def stop(self) -> None:
        if self._subscriber is not None:
            try:
                self._subscriber.undeclare()
            except Exception as e:
                logger.debug("undeclare: %s", e)
            self._subscriber = None
        if self._session is not None:
            self._session.close()
            self._session = None
