"""What a drone's next round is linearised about: its last few full plans, by round (the ADMM's
plans past the replan, which the committed plans brake out of), and the one of them or the
flown plan shifted to the new start (`WarmStarts.linearisation`).
"""

from __future__ import annotations

from planner.protocol.plan import Plan

AHEADS = 4
"""Rounds of full plans kept for warm starts (the station may fly one a few rounds old)."""


class WarmStarts:
    """One drone's full plans of its last `AHEADS` rounds (the station may fly one a few rounds
    old: a late plan is not flown)."""

    def __init__(self) -> None:
        self._aheads: dict[int, Plan] = {}

    @property
    def latest(self) -> Plan | None:
        """The full plan of the last round, past the replan (not braking)."""
        return self._aheads[max(self._aheads)] if self._aheads else None

    def keep(self, plan: Plan) -> None:
        """Keep the full plan of round `plan.round_id`, forgetting those `AHEADS` older."""
        self._aheads = {r: a for r, a in self._aheads.items() if r > plan.round_id - AHEADS}
        self._aheads[plan.round_id] = plan

    def linearisation(self, flown: Plan | None, t0: float, max_acc: float) -> Plan | None:
        """The plan to linearise about from `t0` [s]: the flown plan `flown` shifted to it
        (`Plan.shifted`: padded braking at `max_acc` [m/s^2] per axis),
        or the full plan it was cut from when that is kept; None without one, or when it ends
        before `t0`."""
        basis = flown
        ahead = None if basis is None else self._aheads.get(basis.round_id)
        if basis is not None and basis.candidate != "tail" and ahead is not None:
            # The committed plan brakes after the replan; the ADMM's plan it was cut from
            # goes on towards the goal and is the better linearisation.
            basis = ahead
        if basis is not None and basis.t_end > t0 + 1e-9:
            return basis.shifted(t0, max_acc)
        return None
