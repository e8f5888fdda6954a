"""Per-vehicle tracking margins that hold: a vehicle that tracks its plans worse than its share
of the tracking margin has its pairs planned wider, from its measured tracking (issue 25).

The planner keeps every pair `tracking_margin` apart on top of min_separation
(gcs.planning.backends.planned_config). That covers the pair while each of its two vehicles
stays within half of it, its share, of its plan. A vehicle that does not (a lagging or pushed
vehicle, an overloaded link) is measured: at each replan, the largest error from its plan over
each of the last `rounds` replan periods (the streamer's setpoints,
`StationLog.tracking_offsets`), measured from the offset the whole fleet shares
(`MarginMonitor.margins`: vehicles that sag together stay as far apart). When the largest of
those, with a `cushion`, is more than its share, its pairs keep the excess on top
(`ReplanRequest.margins`: drones i and j keep min_separation + tracking_margin + w_i +
w_j; i keeps min_separation + tracking_margin + w_i from a lost vehicle), logged, rather than
flying uncertified. The widening relaxes as the measured tracking does, `rounds` periods later.
It is bounded by `limit` [m]: a vehicle beyond it is not tracking at all (warned about). The
lost vehicles and the flight area do not share the fleet's offset: against them a vehicle
has its widening and the tracking margin alone.

With onboard execution each companion plans its own rounds and no station widens them.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from flightmath.log_throttle import Throttle

Array = npt.NDArray[np.float64]

logger = logging.getLogger(__name__)

LOG_PERIOD = 5.0
"""[s] A vehicle's repeated "cannot be widened enough" warning is logged once per this."""


@dataclass(frozen=True)
class MarginSettings:
    """How the per-vehicle margins follow the measured tracking.

    Attributes:
        tracking_margin: The pairs' margin the planner keeps [m] (`StationConfig`).
        rounds: The widening covers the worst of this many replan periods.
        cushion: The measured error is taken this share larger.
        step: Widenings are rounded up to a multiple of this [m] (fewer changes).
        limit: Largest widening [m].
    """

    tracking_margin: float = 0.1
    rounds: int = 5
    cushion: float = 0.2
    step: float = 0.01
    limit: float = 0.5

    @property
    def share(self) -> float:
        """[m] How far one vehicle of a pair may be off its plan within the pair's margin."""
        return 0.5 * self.tracking_margin


BIN = 0.04
"""[s] Offsets of the vehicles this close in time are compared (two setpoints at 50 Hz)."""


def beyond_common(rows: Sequence[tuple[Array, Array]]) -> list[float]:
    """Per vehicle, from its setpoints' times (n,) [s] and offsets (n, 3) [m], the largest
    distance [m] of its offsets from the fleet's common offset at that time: the median, over
    the vehicles with a setpoint in the same `BIN`, of their mean offsets there (0 without
    setpoints)."""
    bins = [np.floor(t / BIN).astype(np.int64) for t, _ in rows]
    every = np.concatenate(bins) if bins else np.zeros(0, np.int64)
    if every.size == 0:
        return [0.0] * len(rows)
    keys = np.unique(every)
    means = np.full((len(rows), keys.size, 3), np.nan)
    for i, ((_, o), b) in enumerate(zip(rows, bins)):
        if b.size:
            k = np.searchsorted(keys, b)
            total = np.zeros((keys.size, 3))
            np.add.at(total, k, o)
            count = np.bincount(k, minlength=keys.size)[:, None]
            means[i] = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    common = np.nanmedian(means, axis=0)  # (bins, 3): every bin has a vehicle
    return [float(np.linalg.norm(o - common[np.searchsorted(keys, b)], axis=1).max(initial=0.0))
            for (_, o), b in zip(rows, bins)]


class MarginMonitor:
    """Measures each of `size` vehicles' tracking and widens its margin where it needs it.

    Args:
        size: Vehicles in the fleet.
        settings: Margin settings.
        clock: Monotonic clock [s] for the warnings' rate limit.
    """

    def __init__(self, size: int, settings: MarginSettings,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self.widening = np.zeros(size)
        """[m] Per vehicle, its pairs' separation on top of the tracking margin."""
        self.widened = 0
        """Times a vehicle's margin was widened (each logged)."""
        self.widest = 0.0
        """[m] The largest widening so far."""
        self._read = [0] * size  # errors of each vehicle already read
        self._periods: list[deque[float]] = [deque(maxlen=settings.rounds) for _ in range(size)]
        self._throttle = Throttle(logger, LOG_PERIOD, clock)

    def margins(self, times: Sequence[Sequence[float]],
                offsets: Sequence[Sequence[tuple[float, float, float]]],
                round_id: int) -> Array | None:
        """Close the replan period: read each vehicle's offsets from its plan (plan less
        position, fleet frame) [m] at its setpoints' times [s] since the last call
        (`offsets[i]`, `times[i]`: growing lists of one length), and return the margins [m]
        (M,) of round `round_id`'s request; None while no vehicle needs one.

        Each vehicle is measured from the fleet's common offset c(t) (the median of the
        vehicles' offsets within `BIN` of each other): for any c(t), |o_i - o_j| <= |o_i - c|
        + |o_j - c| at each t, so the pairs stay covered, and an offset every vehicle shares
        (a hover thrust all of them have wrong: they sag together) widens none."""
        s = self.settings
        rows = []
        for i in range(len(self._periods)):
            start, end = self._read[i], min(len(offsets[i]), len(times[i]))
            rows.append((np.asarray(times[i][start:end], float),
                         np.asarray(offsets[i][start:end], float).reshape(-1, 3)))
            self._read[i] = end
        for period, worst in zip(self._periods, beyond_common(rows)):
            period.append(worst)
        for i, period in enumerate(self._periods):
            worst = max(period, default=0.0)
            need = max(worst * (1.0 + s.cushion) - s.share, 0.0)
            need = float(np.ceil(need / s.step - 1e-9) * s.step) if need > 0 else 0.0
            if need > s.limit:
                self._throttle.warning(
                    f"limit {i}",
                    "vehicle %d: %.2f m off its plan, more than its margin can be widened "
                    "(%.2f m): its separation is not certified", i, worst, s.limit,
                )  # fmt: skip
                need = s.limit
            before = float(self.widening[i])
            if abs(need - before) < 1e-9:
                continue
            self.widening[i] = need
            self.widest = max(self.widest, need)
            if need > before:
                self.widened += 1
            logger.info(
                "vehicle %d: up to %.3f m off its plan (beyond the fleet's common offset) over the "
                "last %d replan periods (its "
                "share of the %.2f m tracking margin: %.3f m): its pairs keep %.2f m more from "
                "round %d on (was %.2f m)",
                i, worst, len(period), s.tracking_margin, s.share, need, round_id, before,
            )  # fmt: skip
        return self.widening.copy() if self.widening.any() else None
