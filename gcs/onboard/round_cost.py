"""What a companion's flight rounds cost it: CPU, messages and wall time
(`benchmarks/bench_onboard.py` reads it)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any


@dataclass
class RoundCost:
    """What the flight's rounds (the warm-up's not counted) cost this companion.

    Attributes:
        rounds: Flight rounds planned.
        planner_cpu: [s] CPU of the planning thread in them.
        process_cpu: [s] CPU of the whole process from the first flight round's start to
            the last one's end (its loop, zenoh's threads, the setpoint stream).
        puts, put_bytes: The agent's ADMM messages put in them, and their bytes.
        reports, report_bytes: Reports put (in and out of the rounds) and their bytes.
        walls: [s] each flight round's wall time, from its start to its plan.
    """

    rounds: int = 0
    planner_cpu: float = 0.0
    process_cpu: float = 0.0
    puts: int = 0
    put_bytes: int = 0
    reports: int = 0
    report_bytes: int = 0
    walls: list[float] = field(default_factory=list)
    _start: tuple[float, int, int] | None = None

    def count(self, flight: bool, planner_cpu: float, wall: float, transport: Any) -> None:
        now = (time.process_time(), transport.sent, transport.sent_bytes)
        if not flight:
            return
        if self._start is None:  # from the first flight round's end on
            self._start = now
            return
        self.rounds += 1
        self.walls.append(wall)
        self.planner_cpu += planner_cpu
        self.process_cpu = now[0] - self._start[0]
        self.puts, self.put_bytes = now[1] - self._start[1], now[2] - self._start[2]
