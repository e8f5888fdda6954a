"""The margin for estimation error: separation that holds on the truth, not the estimates.

The station plans on estimated positions. If vehicle i's estimate is off by at most e_i, two
vehicles kept d apart in their estimates are at least d - e_i - e_j apart in truth; so the
planner keeps min_separation + (e_i + e_j) for the worst pair, i.e. the two largest e_i. Each
e_i is the vehicle's own reported accuracy (`Telemetry.position_accuracy`, from its EKF's
position covariance) where the autopilot reports one, else the fleet file's
`station.position_uncertainty`. The margin is fixed when the flight starts (the planner's
separation is part of its configuration) and is reported in the log and the summary.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class EstimationMargin:
    """The margin [m] added to the planner's separation, and where each vehicle's part came from.

    Attributes:
        margin: Sum of the two largest uncertainties (the one, for a single vehicle) [m].
        uncertainties: Per vehicle, the position uncertainty used [m].
        reported: Per vehicle, whether it came from the autopilot (else the configured one).
    """

    margin: float
    uncertainties: tuple[float, ...]
    reported: tuple[bool, ...]

    def describe(self) -> str:
        parts = ", ".join(
            f"{i}: {u:.2f} m {'reported' if r else 'configured'}"
            for i, (u, r) in enumerate(zip(self.uncertainties, self.reported))
        )
        return f"estimation margin {self.margin:.2f} m (position uncertainty {parts})"


def estimation_margin(accuracies: Sequence[float], configured: float) -> EstimationMargin:
    """The margin from each vehicle's reported accuracy [m] (NaN: none, use `configured` [m])."""
    reported = tuple(math.isfinite(a) and a >= 0 for a in accuracies)
    used = tuple(float(a) if r else configured for a, r in zip(accuracies, reported))
    worst = sorted(used, reverse=True)[:2]
    return EstimationMargin(float(sum(worst)), used, reported)
