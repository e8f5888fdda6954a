"""The telemetry board: each vehicle's latest telemetry and fleet-frame state, written by the
setpoint streamer and read by the station, in shared memory when they are two processes.

Latest-value semantics, never a queue: a station stalled for seconds finds the state of now
when it wakes, and the streamer never waits for it (a pipe would fill and block it). Each row
is guarded by a sequence number (a seqlock: odd while the writer is in the row; a reader that
sees it odd or changed reads again), so a read never mixes two samples. The streamer also
writes, per vehicle, the time of its last setpoint and the longest recent gaps in its stream
and in the telemetry (what tells a station-caused failsafe from a pilot's mode change), and
per loop the time of its last tick.

Times are `time.monotonic` [s], the same clock in every process of the machine.
"""

from __future__ import annotations

import math
import mmap
import os
import tempfile

import numpy as np
import numpy.typing as npt

from gcs.vehicles.session import Telemetry

Array = npt.NDArray[np.float64]

ROW = np.dtype([
    ("seq", "<u8"),
    ("position_ned", "<f8", 3), ("velocity_ned", "<f8", 3), ("position_time", "<f8"),
    ("roll", "<f8"), ("pitch", "<f8"), ("yaw", "<f8"),
    ("flight_mode", "S32"), ("armed", "?"), ("landed_state", "S16"), ("last_update", "<f8"),
    ("samples", "<i8"), ("global_position", "<f8", 3), ("position_accuracy", "<f8"),
    ("gps_correction", "<f8", 3),
    ("fleet_position", "<f8", 3), ("fleet_velocity", "<f8", 3),
    ("link_state", "S16"),
    ("setpoint_time", "<f8"),
    ("stream_gap", "<f8"), ("stream_gap_end", "<f8"),
    ("telemetry_gap", "<f8"), ("telemetry_gap_end", "<f8"),
])  # fmt: skip
"""One vehicle's row."""
HEADER = np.dtype([("tick", "<f8"), ("loop_gap", "<f8"), ("loop_gap_end", "<f8")])
"""The streamer loop's row: its last tick, its longest recent gap and when that ended."""


def _text(raw: bytes) -> str:
    return raw.decode("utf-8", errors="replace")


SHM_DIR = "/dev/shm" if os.path.isdir("/dev/shm") else None
"""Where a shared board's file lives (memory-backed on Linux; the temp dir elsewhere)."""


class TelemetryBoard:
    """`size` vehicle rows and the loop's row, shared between processes (a memory-mapped file,
    `name` its path) or in this process only.

    Args:
        size: Vehicles.
        name: Attach to the board another process made (its `name`); None with `shared`:
            make one.
        shared: Shared between processes rather than a plain array.
    """

    def __init__(self, size: int, name: str | None = None, shared: bool = False) -> None:
        self.size = size
        nbytes = HEADER.itemsize + ROW.itemsize * size
        self._map: mmap.mmap | None = None
        self._path: str | None = None
        buffer: bytearray | mmap.mmap
        self._owner = name is None  # it made the board: it initialises and removes it
        if shared or name is not None:
            if name is None:
                fd, name = tempfile.mkstemp(prefix="swarm-gcs-board-", dir=SHM_DIR)
                os.ftruncate(fd, nbytes)
            else:
                fd = os.open(name, os.O_RDWR)
            try:
                self._map = buffer = mmap.mmap(fd, nbytes)
            finally:
                os.close(fd)
            self._path = name
        else:
            buffer = bytearray(nbytes)
        self.header = np.ndarray((1,), HEADER, buffer=buffer, offset=0)
        self.rows = np.ndarray((size,), ROW, buffer=buffer, offset=HEADER.itemsize)
        if self._owner:
            self.rows[:] = np.zeros(size, ROW)
            for key in ("position_ned", "velocity_ned", "roll", "pitch", "yaw",
                        "global_position", "position_accuracy", "fleet_position",
                        "fleet_velocity"):
                self.rows[key] = math.nan
            for key in ("position_time", "last_update", "setpoint_time"):
                self.rows[key] = -math.inf
            self.rows["flight_mode"] = b"UNKNOWN"
            self.rows["landed_state"] = b"UNKNOWN"
            self.rows["link_state"] = b"idle"
            self.header[:] = np.zeros(1, HEADER)

    @property
    def name(self) -> str | None:
        """The shared board's path (None for a board in this process only)."""
        return self._path

    # --- the writer (the streamer) ------------------------------------------------------------

    def publish(self, i: int, tel: Telemetry, position: Array, velocity: Array,
                link_state: str) -> None:
        """Vehicle i's telemetry, fleet-frame state and session state, as of now."""
        row = self.rows[i : i + 1]
        row["seq"] += 1
        row["position_ned"] = tel.position_ned
        row["velocity_ned"] = tel.velocity_ned
        row["position_time"] = tel.position_time
        row["roll"], row["pitch"], row["yaw"] = tel.roll, tel.pitch, tel.yaw
        row["flight_mode"] = tel.flight_mode.encode()[:32]
        row["armed"] = tel.armed
        row["landed_state"] = tel.landed_state.encode()[:16]
        row["last_update"] = tel.last_update
        row["samples"] = tel.samples
        row["global_position"] = tel.global_position
        row["position_accuracy"] = tel.position_accuracy
        row["gps_correction"] = tel.gps_correction
        row["fleet_position"] = position
        row["fleet_velocity"] = velocity
        row["link_state"] = link_state.encode()[:16]
        row["seq"] += 1

    def sent(self, i: int, t: float) -> None:
        """Vehicle i's setpoint sent at `t` [s]."""
        self.rows["setpoint_time"][i] = t

    def gap(self, i: int, kind: str, length: float, end: float) -> None:
        """A gap of `length` [s] in vehicle i's "stream" or "telemetry", ended at `end` [s]."""
        self.rows[f"{kind}_gap"][i] = length
        self.rows[f"{kind}_gap_end"][i] = end

    def tick(self, t: float, gap: float | None = None) -> None:
        """The loop ticked at `t` [s]; `gap` [s]: it had stopped that long before."""
        self.header["tick"] = t
        if gap is not None:
            self.header["loop_gap"] = gap
            self.header["loop_gap_end"] = t

    # --- the readers (the station) ------------------------------------------------------------

    def row(self, i: int) -> np.void:
        """A consistent copy of vehicle i's row."""
        seq = self.rows["seq"]
        for _ in range(1000):
            before = int(seq[i])
            if before % 2 == 0:
                copy = self.rows[i].copy()
                if int(seq[i]) == before:
                    return copy
        return self.rows[i].copy()  # a writer that died mid-row: the last bytes there

    def telemetry(self, i: int) -> Telemetry:
        r = self.row(i)
        return Telemetry(
            position_ned=np.array(r["position_ned"]), velocity_ned=np.array(r["velocity_ned"]),
            position_time=float(r["position_time"]), roll=float(r["roll"]),
            pitch=float(r["pitch"]), yaw=float(r["yaw"]),
            flight_mode=_text(r["flight_mode"]), armed=bool(r["armed"]),
            landed_state=_text(r["landed_state"]), last_update=float(r["last_update"]),
            samples=int(r["samples"]),
            global_position=(float(r["global_position"][0]), float(r["global_position"][1]),
                             float(r["global_position"][2])),
            position_accuracy=float(r["position_accuracy"]),
            gps_correction=np.array(r["gps_correction"]),
        )  # fmt: skip

    def fleet_state(self, i: int) -> tuple[Array, Array]:
        """Vehicle i's position [m] and velocity [m/s] in the fleet frame (NaN before data)."""
        r = self.row(i)
        return np.array(r["fleet_position"]), np.array(r["fleet_velocity"])

    def link_state(self, i: int) -> str:
        return _text(self.rows["link_state"][i])

    def gaps(self, i: int) -> dict[str, float]:
        """Vehicle i's last setpoint time and its recent stream and telemetry gaps [s], and
        the loop's."""
        r = self.rows[i]
        h = self.header[0]
        return {
            "setpoint_time": float(r["setpoint_time"]),
            "stream_gap": float(r["stream_gap"]), "stream_gap_end": float(r["stream_gap_end"]),
            "telemetry_gap": float(r["telemetry_gap"]),
            "telemetry_gap_end": float(r["telemetry_gap_end"]),
            "loop_gap": float(h["loop_gap"]), "loop_gap_end": float(h["loop_gap_end"]),
            "tick": float(h["tick"]),
        }  # fmt: skip

    def close(self) -> None:
        """Detach (and, for the board that made the file, remove it)."""
        if self._map is None:
            return
        mapped, self._map = self._map, None
        del self.header, self.rows  # no view may outlive the buffer
        mapped.close()
        if self._owner and self._path is not None:
            os.unlink(self._path)
