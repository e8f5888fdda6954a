"""The live terminal view of a flight (rich): one row per drone, the minimum separation so far,
the last replan time, deadline misses, failsafes, resumed vehicles, the longest stall, and a
progress bar over the scenario's duration.

It draws the station's published snapshot (`gcs.station.operator.snapshot`), the one the operator
console shows too, so both say the same."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING

from planner.scenarios.scenario import Scenario

if TYPE_CHECKING:
    from rich.console import Group

    from gcs.station.ground_station import GroundStation
    from gcs.station.operator.snapshot import StationSnapshot

REFRESH_PERIOD = 0.25
"""[s] Between two renders."""


def _shown(value: float | None, digits: int = 2, width: int = 6) -> str:
    return "-".rjust(width) if value is None else f"{value:{width}.{digits}f}"


class LiveView:
    """Renders `station`'s published snapshots while it flies `scenario`; `run()` until
    cancelled."""

    def __init__(self, station: GroundStation, scenario: Scenario) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.station = station
        self.scenario = scenario
        self._progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:.1f}/{task.total:.1f} s"),
            TimeRemainingColumn(),
        )
        self._bar = self._progress.add_task(scenario.name, total=scenario.duration)

    @property
    def min_separation(self) -> float:
        """[m] The smallest distance between two drones the snapshots have seen (inf: none)."""
        snapshot = self.station.snapshots.latest
        value = None if snapshot is None else snapshot.figures.min_separation
        return math.inf if value is None else value

    def render(self) -> Group:
        from rich.console import Group
        from rich.markup import escape
        from rich.table import Table

        snapshot: StationSnapshot | None = self.station.snapshots.latest
        if snapshot is None:
            return Group(f"{self.scenario.name}: waiting for the station", self._progress)
        f = snapshot.figures
        t = max(snapshot.t or 0.0, 0.0)
        last = None if f.last_replan is None else f.last_replan * 1e3
        table = Table(
            title=f"{snapshot.scenario}: t = {t:5.1f} s   min separation so far "
            f"{_shown(f.min_separation, 3, 0)} m (delta {f.required:g})   replan "
            f"{_shown(last, 1, 0)} ms   misses {f.deadline_misses}   uncertified "
            f"{f.uncertified}   messages lost {f.messages_lost}   failsafes {f.failsafes}   "
            f"resumed {f.resumed}   longest stall {f.longest_stall:.2f} s"
        )
        settled = self.station.log.steady_state_errors()  # the station's, at its goal
        columns = ("drone", "x [m]", "y [m]", "z [m]", "to goal [m]", "settled at [m]", "mode",
                   "link")  # fmt: skip
        for column in columns:
            table.add_column(escape(column), justify="right")
        for v in snapshot.vehicles:
            p = v.position
            d = (
                math.dist(p, v.goal)  # type: ignore[arg-type]
                if p is not None and v.goal is not None
                else None
            )
            table.add_row(
                str(v.id),
                *(_shown(None if p is None else p[k]) for k in range(3)),
                _shown(d, 3),
                _shown(settled[v.id] if 0 <= v.id < len(settled) else None, 3),
                v.mode,
                v.state,
            )
        self._progress.update(self._bar, completed=min(t, self.scenario.duration))
        return Group(table, self._progress)

    async def run(self) -> None:
        from rich.live import Live

        self.station.snapshots.watch()
        try:
            with Live(self.render(), refresh_per_second=4, transient=False) as view:
                while True:
                    await asyncio.sleep(REFRESH_PERIOD)
                    view.update(self.render())
        finally:
            self.station.snapshots.unwatch()
