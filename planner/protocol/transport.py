"""How agents reach each other. The ADMM agent never sees this: a runner moves its messages.

`Transport` is the narrow boundary: `send` a message to a set of receivers (a sender's Copies
of an exchange to each of its receivers, that receiver taking its own row), `receive` the
messages of one exchange from a set of senders. `InProcessTransport` keeps mailboxes in memory;
`LossyTransport` wraps one and drops messages (a scenario's [network] loss, and tests).
`planner.protocol.zenoh_transport.ZenohTransport` implements the same Protocol across processes and
machines.
"""

from __future__ import annotations

import random
import threading
import time
from collections.abc import Callable, Iterable
from typing import Protocol

from planner.config import NetworkConfig
from planner.exceptions import TransportError
from planner.protocol.messages import Copies, Message, message_key


class Transport(Protocol):
    def send(self, msg: Message, receivers: Iterable[int]) -> None:
        """Deliver `msg` to each receiver's mailbox (Copies: to those of its receivers)."""

    def receive(
        self, receiver: int, key: tuple[str, int, int], senders: Iterable[int], timeout: float
    ) -> dict[int, Message]:
        """Messages of exchange `key` from `senders`; waits up to `timeout` [s] for all.

        Returns what arrived (a missing sender means a lost message or peer). Receiving does
        not consume: the mail of a round stays readable until the round is forgotten.
        """


class WaitingBoard:
    """What a board of mail shares, whatever carries the mail: a condition its receivers wait
    on, and how many are waiting (a post notifies only when someone waits)."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._waiting = 0

    def _wait_for(
        self, collect: Callable[[], dict[int, Message]], count: int, timeout: float
    ) -> dict[int, Message]:
        """`collect()` once it holds `count` messages, or what it holds after `timeout` [s]."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                got = collect()
                remaining = deadline - time.monotonic()
                if len(got) == count or remaining <= 0:
                    return got
                self._waiting += 1
                try:
                    self._cond.wait(remaining)
                finally:
                    self._waiting -= 1


class InProcessTransport(WaitingBoard):
    """A message board in memory, safe to use from several threads.

    Every message is posted once with the set of its receivers (a broadcast to 23 neighbours,
    or one sender's Copies to them, is one dictionary write). A receiver reads the messages of
    one exchange addressed to it.
    """

    def __init__(self) -> None:
        super().__init__()
        Key = tuple[str, int, int]
        self._broadcast: dict[Key, dict[int, tuple[Message, frozenset[int]]]] = {}
        self.sent = 0

    def send(self, msg: Message, receivers: Iterable[int]) -> None:
        targets = frozenset(receivers)
        if isinstance(msg, Copies):
            targets = targets & frozenset(msg.receivers)
        if not targets:
            return
        key = message_key(msg)
        with self._cond:
            posts = self._broadcast.setdefault(key, {})
            old = posts.get(msg.sender)
            if old is not None and old[0] is msg:
                # the same message again (the Final's copies): it reaches whoever any copy
                # reached (a copy replacing the last one's receivers made the copies useless)
                targets = targets | old[1]
            posts[msg.sender] = (msg, targets)
            self.sent += len(targets)
            if self._waiting:
                self._cond.notify_all()

    def _collect(
        self, receiver: int, key: tuple[str, int, int], wanted: set[int]
    ) -> dict[int, Message]:
        got: dict[int, Message] = {}
        posts = self._broadcast.get(key)
        if posts is not None:
            for sender in wanted:
                post = posts.get(sender)
                if post is not None and receiver in post[1]:
                    got[sender] = post[0]
        return got

    def receive(
        self, receiver: int, key: tuple[str, int, int], senders: Iterable[int], timeout: float
    ) -> dict[int, Message]:
        wanted = set(senders)
        return self._wait_for(lambda: self._collect(receiver, key, wanted), len(wanted), timeout)

    def forget_round(self, round_id: int) -> None:
        """Drop the mail of finished rounds (up to and including `round_id`)."""
        with self._cond:
            for key in [k for k in self._broadcast if k[1] <= round_id]:
                del self._broadcast[key]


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
        if kept and isinstance(msg, Copies):
            msg = msg.only(kept)  # each row is lost on its own
        if kept:
            self.inner.send(msg, kept)

    def receive(
        self, receiver: int, key: tuple[str, int, int], senders: Iterable[int], timeout: float
    ) -> dict[int, Message]:
        return self.inner.receive(receiver, key, senders, timeout)

    def forget_round(self, round_id: int) -> None:
        forget = getattr(self.inner, "forget_round", None)
        if forget is not None:
            forget(round_id)


def network_transport(network: NetworkConfig) -> Transport:
    """The in-process board, losing messages as the scenario's [network] table says."""
    board = InProcessTransport()
    if network.loss == 0.0:
        return board
    return LossyTransport(board, network.loss, network.seed)
