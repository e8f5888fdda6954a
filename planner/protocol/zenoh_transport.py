"""The planner's messages over eclipse-zenoh: sessions and `ZenohTransport`.

The key expressions are planner/protocol/zenoh_keys.py's.

A message is put once, whatever its number of receivers: the receivers are in the key, so
zenoh routes it to each of them (and to no other agent), and an agent receives only what is
addressed to it. A broadcast to d neighbours is one put, and so are a sender's Copies of an
iteration (each receiver takes its own row). A message to an agent of the same transport (one
process's drones) is not put but handed over in memory, as in process.

This module is the one place the planner touches the network; the ADMM never sees it.
"""

from __future__ import annotations

import functools
import json
import logging
import threading
import time
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from planner.exceptions import TransportError, WireError
from planner.protocol import wire, wire_messages
from planner.protocol.messages import Copies, Message, message_key
from planner.protocol.transport import WaitingBoard
from planner.protocol.zenoh_keys import (  # noqa: F401  (imported from here too)
    KEY_PREFIX,
    admm_key,
    admm_subscription,
    alive_key,
    drone_of,
    fleet_key,
    liveliness_change,
    mission_key,
    plan_key,
    request_key,
    state_key,
    station_alive_key,
)

logger = logging.getLogger(__name__)

LOG_EVERY = 5.0
"""[s] At most one warning about dropped messages per this period (with the counts)."""

KEEP_ROUNDS = 4
"""Rounds of mail a transport keeps at most (mail of a round an agent has not reached yet is
kept; beyond this the oldest is dropped)."""


PUBLISHERS = 64
"""Publishers a transport keeps declared at most (one per kind and set of receivers)."""


def zenoh_config(
    file: str | Path | None = None,
    settings: Mapping[str, Any] | None = None,
) -> Any:
    """A zenoh.Config: `file` (JSON5) or zenoh's defaults with multicast scouting off, then
    `settings` (key -> JSON-able value, e.g. {"connect/endpoints": ["tcp/127.0.0.1:7447"]})."""
    import zenoh

    if file is not None:
        try:
            cfg = zenoh.Config.from_file(str(file))
        except Exception as e:
            raise TransportError(f"zenoh config {file}: {e}; check the JSON5 and its keys") from e
    else:
        cfg = zenoh.Config()
        cfg.insert_json5("scouting/multicast/enabled", "false")
    for key, value in (settings or {}).items():
        try:
            cfg.insert_json5(key, json.dumps(value))
        except Exception as e:
            raise TransportError(f"zenoh setting {key} = {value!r}: {e}") from e
    return cfg


def congestion_control(block: bool) -> Any:
    """zenoh's BLOCK (a put waits for room in a congested link) or DROP (after zenoh's
    `wait_before_drop`, the message is dropped): `ZenohTransport`'s `block`."""
    import zenoh

    return zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP


def open_session(file: str | Path | None = None, settings: Mapping[str, Any] | None = None) -> Any:
    """An open zenoh session (`zenoh_config`); the caller closes it."""
    import zenoh

    try:
        return zenoh.open(zenoh_config(file, settings))
    except TransportError:
        raise
    except Exception as e:
        raise TransportError(
            f"zenoh session could not open ({e}); check the endpoints and credentials"
        ) from e


class DropLog:
    """Counts dropped messages by reason; logs them at most once per `LOG_EVERY` seconds."""

    def __init__(self, what: str) -> None:
        self.what = what
        self.counts: Counter[str] = Counter()
        self._logged = Counter[str]()
        self._last = -float("inf")
        self._lock = threading.Lock()

    def drop(self, reason: str, detail: str) -> None:
        with self._lock:
            self.counts[reason] += 1
            if reason in QUIET:
                logger.debug("%s: dropped %s", self.what, detail)
                return
            now = time.monotonic()
            if now - self._last < LOG_EVERY:
                return
            self._last = now
            new = self.counts - self._logged
            self._logged = Counter(self.counts)
        logger.warning("%s: dropped %s (latest: %s)", self.what, dict(new), detail)

    @property
    def total(self) -> int:
        return sum(self.counts.values())


def received_plan(sample: Any, fleet: str, size: int, drops: DropLog) -> wire.PlanReport | None:
    """A zenoh sample's agent plan on ``plan/<drone>`` of a fleet of `size`, or None with the
    drop counted in `drops`: the one way a subscriber takes plans, in zenoh's thread
    (nothing raises into it)."""
    key = str(sample.key_expr)
    try:
        report = wire.decode_plan(sample.payload.to_bytes(), fleet)
        if drone_of(key) != report.plan.drone or report.plan.drone >= size:
            raise WireError("malformed", f"plan of drone {report.plan.drone} on {key}")
        return report
    except WireError as e:
        drops.drop(e.reason, f"{key}: {e}")
    except Exception as e:  # never into zenoh's thread
        drops.drop("malformed", f"{key}: {type(e).__name__}: {e}")
    return None


def note_liveliness(sample: Any, alive: set[int],
                    cond: threading.Condition) -> tuple[int | None, bool]:
    """A liveliness sample's change put in `alive` (the drones whose agents hold a token)
    under `cond`, whose waiters are woken: (its drone, whether it came), the drone None for
    another key."""
    drone, came = liveliness_change(sample)
    if drone is None:
        return None, came
    with cond:
        if came:
            alive.add(drone)
        else:
            alive.discard(drone)
        cond.notify_all()
    return drone, came


Key = tuple[str, int, int]

QUIET = frozenset({"stale"})
"""Drop reasons that are part of normal work (a Final's second copy after its round ended):
counted, logged at debug level only."""


class ZenohTransport(WaitingBoard):
    """A `planner.protocol.transport.Transport` over a zenoh session, for the agents of `drones`.

    Args:
        session: An open zenoh session (the caller's; one per process).
        fleet: Fleet name (the key prefix and the wire's fleet id).
        drones: The drones whose agents receive through this transport.
        horizon: N, to check every message's shape (None: the message's own, until set).
        block: When the link is congested, a put waits for room (True) or, after zenoh's
            `wait_before_drop`, drops the message (False: over a link that can go dark,
            where a waiting put would stall the round, and a router forwarding to it every
            other drone's messages too, for up to zenoh's `wait_before_close`, 5 s).

    Each local agent subscribes to the messages addressed to it (`admm_subscription`); what
    arrives is decoded and checked in zenoh's thread and filed by exchange. A message that
    cannot be taken (planner/protocol/wire_messages.py; its key's sender and kind must be its
    header's), is from a drone that is not the receiver's neighbour this round (`expect`), or
    belongs to a finished round is dropped and counted in `drops`. The transport's own agents
    hand their messages to each other in memory (the same rules, no put: `sent` counts puts).
    A receiver blocked in `receive` is woken once, by the last message it waits for (or its
    timeout); one waiter per receiver.
    """

    def __init__(self, session: Any, fleet: str, drones: Iterable[int],
                 horizon: int | None = None, block: bool = True) -> None:
        super().__init__()
        self.session = session
        self.block = block
        self.fleet = fleet
        self.horizon = horizon
        self.drones = sorted(set(drones))
        self.drops = DropLog(f"planner messages to {self.drones}")
        self.sent = 0
        self.sent_bytes = 0
        self.received = 0
        self._board: dict[int, dict[Key, dict[int, Message]]] = {i: {} for i in self.drones}
        self._neighbours: dict[tuple[int, int], frozenset[int]] = {}
        self._floor = 0  # rounds below are finished
        # receiver -> (exchange, senders) it waits for: an arrival wakes it only once they are
        # all in (not at every message: each wake-up is a scheduler slice on a busy machine)
        self._awaited: dict[int, tuple[Key, frozenset[int]]] = {}
        self._publishers: dict[str, Any] = {}
        self._keys: dict[tuple[int, str, tuple[int, ...]], str] = {}
        self._parsed_keys: dict[tuple[int, str], tuple[int, str, tuple[int, ...]]] = {}
        self._subscribers = [
            session.declare_subscriber(admm_subscription(fleet, i), functools.partial(
                self._arrived, i))
            for i in self.drones
        ]

    # ------------------------------------------------------------------ sending
    def _put(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            # Not express: zenoh may batch the puts of one phase (a Trajectory to each
            # neighbour, then the Copies) into fewer frames, which measured faster here (replan
            # p50 67-76 ms against 81-96 ms, seed_custom, 5 processes) at the same latency;
            # reliable, and (`block`) block rather than drop when congested.
            pub = self._publishers[key] = self.session.declare_publisher(
                key, express=False, congestion_control=congestion_control(self.block))
            if len(self._publishers) > PUBLISHERS:  # another graph: the oldest goes
                old = next(iter(self._publishers))
                self._publishers.pop(old).undeclare()
        pub.put(payload)
        self.sent += 1
        self.sent_bytes += len(payload)

    def send(self, msg: Message, receivers: Iterable[int]) -> None:
        """`msg` to all `receivers` (Copies: to those of its receivers): handed over in memory
        to the agents of this transport, one put for the others."""
        targets = sorted(set(receivers))
        if isinstance(msg, Copies):
            if targets != list(msg.receivers):
                msg = msg.only(targets)
            targets = list(msg.receivers)
        got = message_key(msg)
        # Here, as in process, the message is shared, not copied: agents do not write to what
        # they received. (Through zenoh it would cost this process a put, and each local
        # receiver a wake-up in zenoh's thread and a decode: ~0.2 ms a message.)
        for j in targets:
            if j in self._board:
                self._file(j, msg.sender, got, msg, f"{got[0]} from {msg.sender} here")
        remote = [j for j in targets if j not in self._board]
        if remote:
            if isinstance(msg, Copies) and remote != targets:  # only the remote rows go out
                msg = msg.only(remote)
            self._put(self._key(msg.sender, got[0], tuple(remote)),
                      wire_messages.encode(msg, self.fleet))

    def _key(self, sender: int, kind: str, receivers: tuple[int, ...]) -> str:
        """`admm_key`, built once per sender, kind and receivers (it was ~1/6 of a send)."""
        key = self._keys.get((sender, kind, receivers))
        if key is None:
            if len(self._keys) >= 4 * PUBLISHERS:  # another graph: start afresh
                self._keys.clear()
            key = self._keys[(sender, kind, receivers)] = admm_key(
                self.fleet, sender, kind, receivers)
        return key

    # ------------------------------------------------------------------ receiving
    def _parsed(self, receiver: int, key: str) -> tuple[int, str, tuple[int, ...]]:
        """(sender, kind, receivers) of an ADMM message's `key` to `receiver`; each key is
        parsed once (a sender puts a few keys, thousands of times)."""
        got = self._parsed_keys.get((receiver, key))
        if got is not None:
            return got
        parts = key.split("/")
        # swarm-gcs / fleet / admm / sender / kind / to / r1 / ... / rk
        if (len(parts) < 7 or parts[5] != "to" or not parts[3].isdigit()
                or not all(p.isdigit() for p in parts[6:])):
            raise WireError("malformed", f"key {key!r} is not admm/<sender>/<kind>/to/...")
        to = tuple(int(p) for p in parts[6:])
        if receiver not in to:
            raise WireError("malformed", f"key {key!r} is not addressed to {receiver}")
        if len(self._parsed_keys) >= 4 * PUBLISHERS:  # another graph: start afresh
            self._parsed_keys.clear()
        got = self._parsed_keys[(receiver, key)] = (int(parts[3]), parts[4], to)
        return got

    def _arrived(self, receiver: int, sample: Any) -> None:  # zenoh's thread
        key = str(sample.key_expr)
        try:
            data = sample.payload.to_bytes()
            sender, kind, to = self._parsed(receiver, key)
            msg = wire_messages.decode(data, self.fleet, self.horizon)
            got = message_key(msg)
            if got[0] != kind:
                raise WireError("malformed", f"key {key!r} holds a {type(msg).__name__}")
            if isinstance(msg, Copies) and msg.receivers != to:
                raise WireError("malformed", f"key {key!r} holds copies to other drones")
            if msg.sender != sender:
                raise WireError("malformed", f"key {key!r} holds a {got[0]} from {msg.sender}")
        except WireError as e:
            self.drops.drop(e.reason, f"{key}: {e}")
            return
        except Exception as e:  # never let a bad sample into zenoh's thread
            self.drops.drop("malformed", f"{key}: {type(e).__name__}: {e}")
            return
        self._file(receiver, sender, got, msg, key)

    def _file(self, receiver: int, sender: int, got: Key, msg: Message, where: str) -> None:
        """File `msg` (exchange `got`, from `sender`) for `receiver`, unless it is stale or
        not from a neighbour of the round (dropped and counted); wake the receiver once its
        last awaited message is in."""
        with self._cond:
            board = self._board.get(receiver)
            if board is None:
                reason = "malformed"
            elif got[1] < self._floor:
                reason = "stale"
            else:
                known = self._neighbours.get((receiver, got[1]))
                reason = "neighbour" if known is not None and sender not in known else ""
            if not reason:
                assert board is not None
                box = board.get(got)
                if box is None:  # a new exchange (only then can a round be too many)
                    box = board[got] = {}
                    self._trim(board)
                box[sender] = msg
                self.received += 1
                awaited = self._awaited.get(receiver)
                if self._waiting and awaited is not None and awaited[0] == got \
                        and awaited[1] <= box.keys():
                    # wake the receiver once, when its last awaited message is in
                    self._cond.notify_all()
        if reason:
            self.drops.drop(reason, f"{where}: round {got[1]} from {sender}")

    def _trim(self, board: dict[Key, dict[int, Message]]) -> None:
        rounds = sorted({k[1] for k in board})
        for old in rounds[:-KEEP_ROUNDS]:
            for k in [k for k in board if k[1] == old]:
                del board[k]

    def expect(self, receiver: int, round_id: int, neighbours: Iterable[int]) -> None:
        """Agent `receiver` talks to `neighbours` in round `round_id`: mail from any other
        drone for that round is dropped (and what came early is purged)."""
        allowed = frozenset(neighbours)
        purged = []
        with self._cond:
            self._neighbours[(receiver, round_id)] = allowed
            board = self._board.get(receiver, {})
            for key, box in board.items():
                if key[1] == round_id:
                    for j in [j for j in box if j not in allowed]:
                        del box[j]
                        purged.append((key[0], j))
        for kind, j in purged:
            self.drops.drop("neighbour", f"{kind} of round {round_id} from {j} to {receiver}")

    def receive(
        self, receiver: int, key: tuple[str, int, int], senders: Iterable[int], timeout: float
    ) -> dict[int, Message]:
        wanted = list(senders)

        def collect() -> dict[int, Message]:
            box = self._board.get(receiver, {}).get(key, {})
            return {j: box[j] for j in wanted if j in box}

        with self._cond:
            self._awaited[receiver] = (key, frozenset(wanted))
            try:
                return self._wait_for(collect, len(wanted), timeout)
            finally:
                self._awaited.pop(receiver, None)

    def forget_round(self, round_id: int) -> None:
        """Drop the mail of finished rounds (up to and including `round_id`); later mail of
        those rounds is dropped as stale."""
        with self._cond:
            self._floor = max(self._floor, round_id + 1)
            for board in self._board.values():
                for key in [k for k in board if k[1] <= round_id]:
                    del board[key]
            for pair in [p for p in self._neighbours if p[1] <= round_id]:
                del self._neighbours[pair]

    def close(self) -> None:
        """Undeclare the subscribers and publishers (the session stays the caller's)."""
        for obj in [*self._subscribers, *self._publishers.values()]:
            try:
                obj.undeclare()
            except Exception as e:  # the session may be closed already
                logger.debug("undeclare: %s", e)
        self._subscribers = []
        self._publishers = {}


def parse_drones(text: str, size: int | None = None) -> Sequence[int]:
    """Drone indices from "0,1,4" or "0-3" (sorted, unique)."""
    out: set[int] = set()
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = part.split("-", 1)
                out.update(range(int(lo), int(hi) + 1))
            elif part:
                out.add(int(part))
    except ValueError as e:
        raise TransportError(f"drones {text!r}: expected indices such as 0,1,4 or 0-3") from e
    if not out or min(out) < 0 or (size is not None and max(out) >= size):
        raise TransportError(f"drones {text!r}: expected indices from 0 such as 0,1,4 or 0-3")
    return sorted(out)
