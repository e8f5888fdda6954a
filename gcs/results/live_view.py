"""The live terminal view of a flight (rich): one row per drone, the minimum separation so far,
the last replan time, deadline misses, and a progress bar over the scenario's duration."""

from __future__ import annotations

import asyncio
import math
from typing import TYPE_CHECKING

import numpy as np

from flightmath.separation import min_pairwise_distance
from planner.scenarios.scenario import Scenario

if TYPE_CHECKING:
    from rich.console import Group

    from gcs.station.ground_station import GroundStation

REFRESH_PERIOD = 0.25
"""[s] Between two renders."""


class LiveView:
    """Renders `station`'s fleet while it flies `scenario`; `run()` until cancelled."""

    def __init__(self, station: GroundStation, scenario: Scenario) -> None:
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        self.station = station
        self.scenario = scenario
        self.min_separation = math.inf
        """[m] The smallest distance between two live drones seen at a render."""
        self._progress = Progress(
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            TextColumn("{task.completed:.1f}/{task.total:.1f} s"),
            TimeRemainingColumn(),
        )
        self._bar = self._progress.add_task(scenario.name, total=scenario.duration)

    def render(self) -> Group:
        from rich.console import Group
        from rich.markup import escape
        from rich.table import Table

        station, scenario = self.station, self.scenario
        positions, _ = station.states()
        goals = station.mission.goals()
        alive = np.all(np.isfinite(positions), axis=1) & station.active()
        if alive.sum() >= 2:
            gap = float(min_pairwise_distance(positions[alive][None])[0])
            self.min_separation = min(self.min_separation, gap)
        t = max(station.time(), 0.0)
        table = Table(
            title=f"{scenario.name}: t = {t:5.1f} s   min separation so far "
            f"{self.min_separation:.3f} m (delta {scenario.planner.min_separation:g})   replan "
            f"{station.last_plan_time * 1e3:.1f} ms   misses "
            f"{station.log.deadline_misses}   uncertified {station.log.uncertified}   "
            f"messages lost {station.log.messages_lost}   failsafes "
            f"{len(station.log.failsafes)}   resumed {len(station.log.resumed)}   longest stall "
            f"{max(station.longest_stall().values()):.2f} s"
        )
        for column in ("drone", "x [m]", "y [m]", "z [m]", "to goal [m]", "mode", "link"):
            table.add_column(escape(column), justify="right")
        for i, link in enumerate(station.links):
            p = positions[i]
            d = float(np.linalg.norm(p - goals[i])) if np.all(np.isfinite(p)) else math.nan
            table.add_row(
                str(i),
                f"{p[0]:6.2f}",
                f"{p[1]:6.2f}",
                f"{p[2]:6.2f}",
                f"{d:6.3f}",
                link.telemetry.flight_mode,
                link.state.value,
            )
        self._progress.update(self._bar, completed=min(t, scenario.duration))
        return Group(table, self._progress)

    async def run(self) -> None:
        from rich.live import Live

        with Live(self.render(), refresh_per_second=4, transient=False) as view:
            while True:
                await asyncio.sleep(REFRESH_PERIOD)
                view.update(self.render())
