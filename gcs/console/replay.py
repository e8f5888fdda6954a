"""A finished run, read back for the console's replay (`swarm-gcs view RUN_DIR`).

From the run directory `swarm-gcs plan` or `sim` wrote: summary.json (figures, goals, events)
and trajectories.csv (t, drone, x, y, z, ... in the fleet frame [m], sample-major), sampled
down to `REPLAY_PERIOD` for the page (each kept sample is a row of the file, unchanged); and,
where `sim` wrote them, truth.csv's flight modes (its times are the simulator's:
summary.json's `sim_offset_s` converts them to station time). The closest pair and the
smallest separation so far at each kept sample are computed here (`flightmath.separation`).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from flightmath.separation import closest_pairs, min_pairwise_distance
from gcs.exceptions import RunDirectoryError

Array = npt.NDArray[np.float64]

REPLAY_PERIOD = 0.1
"""[s] The least time between two samples the page steps through."""
FIGURES = (
    "min_separation", "min_separation_required", "violations", "replans", "deadline_misses",
    "fallbacks", "uncertified", "messages_lost", "estimation_margin", "setpoint_rate_hz",
    "beyond_tracking_margin", "stalls",
)  # fmt: skip
"""The summary's figures the page shows (those present)."""


def _rounded(a: Array, digits: int = 3) -> list[Any]:
    return [[None if not math.isfinite(c) else round(float(c), digits) for c in row] for row in a]


@dataclass(frozen=True)
class Replay:
    """A run, ready for the page: `payload` (see `load_replay`), encoded once (`json`)."""

    path: Path
    payload: dict[str, Any]

    @cached_property
    def json(self) -> bytes:
        return json.dumps(self.payload, separators=(",", ":"), allow_nan=False).encode()


def read_trajectories(path: Path) -> tuple[Array, Array]:
    """Times (K,) [s] and positions (K, M, 3) [m] from a trajectories.csv.

    Raises:
        RunDirectoryError: the file is missing, unreadable or not sample-major.
    """
    try:
        rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as e:
        raise RunDirectoryError(path, f"expected a trajectories.csv of sim or plan ({e})") from e
    if rows.shape[0] == 0 or rows.shape[1] < 5:
        raise RunDirectoryError(path, "expected rows t,drone,x,y,z,...: found none")
    size = int(rows[:, 1].max()) + 1
    if rows.shape[0] % size or not np.array_equal(rows[:size, 1], np.arange(size)):
        raise RunDirectoryError(path, f"expected one row per drone (0..{size - 1}) per sample")
    samples = rows.reshape(-1, size, rows.shape[1])
    return samples[:, 0, 0], samples[:, :, 2:5]


def _every(t: Array, period: float) -> list[int]:
    """Indices of the samples at times t [s] kept for the page: the first, then each one at
    least `period` [s] (less a microsecond of rounding) after the last kept, and the last."""
    keep = [0]
    for k in range(1, len(t)):
        if t[k] - t[keep[-1]] >= period - 1e-6:
            keep.append(k)
    if keep[-1] != len(t) - 1:
        keep.append(len(t) - 1)
    return keep


def _modes(path: Path, offset: float, t: Array, size: int) -> list[list[str | None]] | None:
    """Each vehicle's flight mode at each of the times t [s] (station time), from truth.csv
    (sim time = station time + offset); None without the file."""
    if not path.exists():
        return None
    times: list[list[float]] = [[] for _ in range(size)]
    modes: list[list[str]] = [[] for _ in range(size)]
    with path.open(newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            i = int(row["sysid"]) - 1
            if 0 <= i < size:
                times[i].append(float(row["t"]) - offset)
                modes[i].append(row["mode"])
    out: list[list[str | None]] = [[None] * size for _ in t]
    for i in range(size):
        if not times[i]:
            continue
        idx = np.searchsorted(np.asarray(times[i]), t, side="right") - 1
        for k, j in enumerate(idx):
            out[k][i] = modes[i][j] if j >= 0 else None
    return out


def _events(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """The run's events the summary keeps, in time order."""
    events: list[tuple[float, str, str]] = []
    for lost in summary.get("lost_vehicles") or []:
        events.append((lost["t"], "error", f"vehicle {lost['vehicle']} lost"))
    for vehicle, t, mode in summary.get("failsafes") or []:
        events.append((t, "error", f"vehicle {vehicle} left offboard for {mode}"))
    for t, drone, goal in summary.get("goal_changes") or []:
        events.append((t, "info", f"drone {drone}: goal {goal}"))
    for t, command, vehicle, outcome in summary.get("operator_commands") or []:
        events.append((t, "warning", f"operator {command}: vehicle {vehicle}: {outcome}"))
    events.sort(key=lambda e: e[0])
    return [{"seq": k + 1, "t": round(t, 2), "level": level, "text": text}
            for k, (t, level, text) in enumerate(events)]  # fmt: skip


def load_replay(run_dir: str | Path) -> Replay:
    """The replay of `run_dir`: {scenario, required, figures, t (K,), positions (K, M, 3),
    modes (K, M) or None, closest (K,) of [i, j, d] or None, min_so_far (K,), goals (M, 3) or
    None, events}.

    Raises:
        RunDirectoryError: naming the file that is missing or malformed.
    """
    path = Path(run_dir)
    summary_path = path / "summary.json"
    try:
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise RunDirectoryError(
            summary_path, f"expected the summary.json of a `swarm-gcs sim` or `plan` run ({e})"
        ) from e
    if not isinstance(summary, dict):
        raise RunDirectoryError(summary_path, "expected a JSON object")
    t_all, p_all = read_trajectories(path / "trajectories.csv")
    keep = _every(t_all, REPLAY_PERIOD)
    t, p = t_all[keep], p_all[keep]
    pairs, distances = closest_pairs(p)
    size = p.shape[1]
    offset = summary.get("sim_offset_s")
    modes = _modes(path / "truth.csv", float(offset), t, size) if offset is not None else None
    goals = summary.get("goals")
    payload = {
        "scenario": summary.get("scenario", path.name),
        "run": path.name,
        "required": summary.get("min_separation_required"),
        "figures": {k: summary[k] for k in FIGURES if k in summary},
        "t": [round(float(x), 3) for x in t],
        "positions": [_rounded(sample) for sample in p],
        "modes": modes,
        "closest": [
            None if i < 0 else [int(i), int(j), round(float(d), 3)]
            for (i, j), d in zip(pairs, distances)
        ],
        "min_so_far": [round(float(d), 3) for d in np.minimum.accumulate(min_pairwise_distance(p))]
        if size >= 2
        else None,
        "goals": goals,
        "events": _events(summary),
    }
    return Replay(path, payload)
