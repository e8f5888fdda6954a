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


def parse_goal(key: str, payload: bytes, size: int) -> tuple[int, tuple[float, float, float]]:
    """(drone, goal) from a goal message.

    Raises:
        ValueError: saying what is wrong with the key or the payload.
    """
    last = key.rsplit("/", 1)[-1]
    if not last.isdigit():
        raise ValueError(f"key {key!r}: expected .../goal/<drone index>")
    drone = int(last)
    if drone >= size:
        raise ValueError(f"key {key!r}: drone {drone} is not in this fleet of {size}")
    try:
        value = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"key {key!r}: payload is not JSON ({e})") from e
    ok = isinstance(value, list) and len(value) == 3
    ok = ok and all(
        isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in value
    )
    if not ok:
        raise ValueError(f"key {key!r}: expected a JSON list [x, y, z] of finite numbers [m]")
    return drone, (float(value[0]), float(value[1]), float(value[2]))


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
        try:
            self.on_goal(drone, goal)
        except (ValueError, IndexError) as e:
            self.rejected += 1
            logger.warning("goal for drone %d refused: %s", drone, e)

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
