"""The live view renders a station's fleet: a row per drone, the minimum separation so far."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np
from rich.console import Console

from gcs.results.live_view import LiveView
from planner.scenarios.scenario import parse_scenario


@dataclass
class FakeStation:
    """The parts of a GroundStation the view reads."""

    positions: np.ndarray
    goals: np.ndarray
    now: float = 1.5
    last_plan_time: float = 0.0123
    log: SimpleNamespace = field(
        default_factory=lambda: SimpleNamespace(
            deadline_misses=2, uncertified=1, messages_lost=7,
            failsafes=[(1, 0.9, "HOLD", "station")], resumed=[(1, 1.2)],
        )
    )

    def __post_init__(self) -> None:
        self.mission = SimpleNamespace(goals=lambda: self.goals)
        telemetry = SimpleNamespace(flight_mode="OFFBOARD")
        self.links = [
            SimpleNamespace(telemetry=telemetry, state=SimpleNamespace(value="offboard"))
            for _ in self.positions
        ]

    def states(self) -> tuple[np.ndarray, np.ndarray]:
        return self.positions.copy(), np.zeros_like(self.positions)

    def active(self) -> np.ndarray:
        return np.ones(len(self.positions), dtype=bool)

    def time(self) -> float:
        return self.now

    def longest_stall(self) -> dict[str, float]:
        return {"station": 3.04, "streamer": 0.02}


def text_of(view: LiveView) -> str:
    """The rendered view, runs of white space (the title wraps) collapsed to one space."""
    console = Console(record=True, width=120)
    console.print(view.render())
    return " ".join(console.export_text().split())


def test_live_view_rows_and_the_smallest_separation_seen() -> None:
    scenario = parse_scenario(
        {
            "name": "view",
            "duration": 10.0,
            "drones": [
                {"start": [0.0, 0.0, 0.0], "goal": [1.0, 0.0, 0.0]},
                {"start": [0.0, 1.0, 0.0], "goal": [0.0, 1.0, 0.0]},
                {"start": [5.0, 0.0, 0.0], "goal": [5.0, 0.0, 0.0]},
            ],
        }
    )
    station = FakeStation(
        positions=np.array([[0.0, 0.0, 0.0], [0.0, 0.6, 0.0], [5.0, 0.0, 0.0]]),
        goals=scenario.goals(),
    )
    view = LiveView(station, scenario)  # type: ignore[arg-type]
    text = text_of(view)
    assert "t = 1.5 s" in text and "min separation so far 0.600 m (delta 0.4)" in text
    assert "replan 12.3 ms" in text and "misses 2" in text
    assert "uncertified 1" in text and "messages lost 7" in text
    assert "failsafes 1" in text and "resumed 1" in text and "longest stall 3.04 s" in text
    assert "to goal [m]" in text  # units survive rich markup
    assert "1.000" in text and "0.400" in text  # drone 0 and 1 distances to their goals
    assert text.count("OFFBOARD") == 3
    assert "1.5/10.0 s" in text
    # the minimum is over the flight so far, not the current sample; a lost drone is skipped
    station.positions[1] = [0.0, 2.0, 0.0]
    assert "min separation so far 0.600 m" in text_of(view)
    station.positions[2] = [math.nan] * 3
    station.positions[1] = [0.0, 0.3, 0.0]
    assert "min separation so far 0.300 m" in text_of(view)
