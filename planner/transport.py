"""How agents reach each other. The ADMM agent never sees this: a runner moves its messages.

`Transport` is the narrow boundary: `send` a message to a set of receivers, `receive` the
messages of one exchange from a set of senders. `InProcessTransport` keeps mailboxes in memory;
`LossyTransport` wraps one and drops messages, for tests. The zenoh transport implements the
same Protocol.
"""

from __future__ import annotations

import random
import threading
import time
from collections import defaultdict
from collections.abc import Iterable
from typing import Protocol

from planner.exceptions import TransportError
from planner.messages import Copy, Message, message_key


class Transport(Protocol):
    def send(self, msg: Message, receivers: Iterable[int]) -> None:
        """Deliver `msg` to each receiver's mailbox (a Copy only to its own receiver)."""

    def receive(
        self, receiver: int, key: tuple[str, int, int], senders: Iterable[int], timeout: float
    ) -> dict[int, Message]:
        """Messages of exchange `key` from `senders`; waits up to `timeout` [s] for all.

        Returns what arrived (a missing sender means a lost message or peer).
        """


class InProcessTransport:
    """A message board in memory, safe to use from several threads.

    A message is posted once with the set of its receivers (a broadcast to 23 neighbours is one
    dictionary write); a receiver reads the messages of one exchange addressed to it.
    """

    def __init__(self) -> None:
        self._board: dict[tuple[str, int, int], dict[int, list[tuple[Message, frozenset[int]]]]]
        self._board = defaultdict(lambda: defaultdict(list))
        self._cond = threading.Condition()
        self.sent = 0

    def send(self, msg: Message, receivers: Iterable[int]) -> None:
        targets = frozenset([msg.receiver] if isinstance(msg, Copy) else receivers)
        if not targets:
            return
        with self._cond:
            self._board[message_key(msg)][msg.sender].append((msg, targets))
            self.sent += len(targets)
            self._cond.notify_all()

    def _collect(
        self, receiver: int, key: tuple[str, int, int], wanted: set[int]
    ) -> dict[int, Message]:
        got: dict[int, Message] = {}
        posts = self._board.get(key)
        if posts is None:
            return got
        for sender in wanted:
            for msg, targets in posts.get(sender, ()):
                if receiver in targets:
                    got[sender] = msg
        return got

    def receive(
        self, receiver: int, key: tuple[str, int, int], senders: Iterable[int], timeout: float
    ) -> dict[int, Message]:
        wanted = set(senders)
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                got = self._collect(receiver, key, wanted)
                if len(got) == len(wanted) or time.monotonic() >= deadline:
                    return got
                self._cond.wait(max(0.0, deadline - time.monotonic()))

    def forget_round(self, round_id: int) -> None:
        """Drop the mail of finished rounds (up to and including `round_id`)."""
        with self._cond:
            for key in [k for k in self._board if k[1] <= round_id]:
                del self._board[key]


class LossyTransport:
    """Wraps a transport and drops each message with probability `loss` (seeded)."""

    def __init__(self, inner: Transport, loss: float, seed: int = 0) -> None:
        if not 0.0 <= loss <= 1.0:
            raise TransportError(f"loss must be in [0, 1], got {loss}")
        self.inner = inner
        self.loss = loss
        self._rng = random.Random(seed)
        self.dropped = 0

    def send(self, msg: Message, receivers: Iterable[int]) -> None:
        kept = []
        for r in receivers:
            if self._rng.random() < self.loss:
                self.dropped += 1
            else:
                kept.append(r)
        if isinstance(msg, Copy):
            if msg.receiver in kept:
                self.inner.send(msg, kept)
            return
        if kept:
            self.inner.send(msg, kept)

    def receive(
        self, receiver: int, key: tuple[str, int, int], senders: Iterable[int], timeout: float
    ) -> dict[int, Message]:
        return self.inner.receive(receiver, key, senders, timeout)
