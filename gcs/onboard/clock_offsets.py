"""How far the other companions' clocks are from this one's, seen in their reports.

The rounds are clocked by time: every companion reads round k at station time k x
replan_period by its own clock, so clocks must agree to a few ms (NTP, PTP or GPS time; the
station's epoch is Unix time). Each report carries the wall time its companion put it at
(`DroneReport.sent`). Here, arrival - sent is the sender's clock offset behind this one plus
the link's latency. The least of it over the last `WINDOW` reports is the offset plus the
smallest latency, which a sane link makes small. Beyond `BOUND` either way it is logged
(rate-limited): negative means the sender's clock is ahead by at least that much, positive
that it is behind or its link is that slow.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from collections.abc import Callable

from flightmath.log_throttle import Throttle

logger = logging.getLogger(__name__)

BOUND = 0.05
"""[s] A smallest arrival - sent beyond this, either way, is logged: 6 % of seed_custom's
deadline, against the 15 % a round waits for the others' reports (`GATHER`)."""
WINDOW = 20
"""Reports per drone over which the least arrival - sent is taken."""


class ClockOffsets:
    """The least arrival - sent [s] of each other drone's last `window` reports.

    Args:
        receiver: Whose clock this is, in the log lines ("drone 0", "the station").
        bound: [s] Beyond this, either way, a warning (rate-limited per drone).
        window: Reports per drone the least is taken over.
        wall: Wall clock [s, Unix] (the reports' `sent` is one).
    """

    def __init__(self, receiver: str, bound: float = BOUND, window: int = WINDOW,
                 wall: Callable[[], float] = time.time) -> None:
        self.receiver = receiver
        self.bound = bound
        self.window = window
        self.wall = wall
        self._seen: dict[int, deque[float]] = {}
        self._throttle = Throttle(logger, 10.0)

    def observe(self, sender: int, sent: float) -> None:
        """Drone `sender`'s report put at wall time `sent` [s] (NaN: unknown) arrives now."""
        if not math.isfinite(sent):
            return
        seen = self._seen.setdefault(sender, deque(maxlen=self.window))
        seen.append(self.wall() - sent)
        least = self.offset(sender)
        if len(seen) == self.window and abs(least) > self.bound:
            self._throttle.warning(
                ("clock", sender), "drone %d's reports reach %s %+.0f ms after they were "
                "put, by its clock, at the least over %d (%s): the rounds assume the "
                "companions' clocks agree to a few ms; synchronise them (NTP, PTP or GPS time)",
                sender, self.receiver, 1e3 * least, self.window,
                "its clock is ahead at least that much" if least < 0
                else "its clock is behind, or its link that slow",
            )  # fmt: skip

    def offset(self, sender: int) -> float:
        """[s] The least arrival - sent of `sender`'s last reports (NaN: none seen)."""
        seen = self._seen.get(sender)
        return min(seen) if seen else math.nan

    def offsets(self) -> dict[int, float]:
        """[s] `offset` of every drone heard."""
        return {j: self.offset(j) for j in sorted(self._seen)}
