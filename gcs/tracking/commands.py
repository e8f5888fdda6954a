"""The accelerations the setpoints sent stand for, as the tracking layer's estimators replay
them (`disturbance.DisturbanceObserver`, `prediction.Predictor`)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

KEEP = 100
"""Commands kept: at least this many (2 s at 50 Hz: more than any lag and telemetry age)."""


class CommandHistory:
    """Each command's time [s] (increasing) and acceleration [m/s^2], held from its time on:
    at least the latest `KEEP`. A command at or before the last one's time replaces it."""

    def __init__(self) -> None:
        self.times: list[float] = []
        self.commands: list[tuple[float, float, float]] = []

    def clear(self) -> None:
        self.times.clear()
        self.commands.clear()

    def add(self, t: float, acceleration: Array) -> None:
        a = (float(acceleration[0]), float(acceleration[1]), float(acceleration[2]))
        times = self.times
        if times and t <= times[-1]:
            self.commands[-1] = a
            return
        times.append(t)
        self.commands.append(a)
        if len(times) > 2 * KEEP:
            del times[:KEEP], self.commands[:KEEP]
