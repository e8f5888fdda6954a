"""Real ArduCopter SITL (../shared/arducopter-sitl, built-in physics) for integration tests:
start instances, record the simulator's truth and the autopilot's estimate, stop them.

`run-arducopter I` starts instance I: system id I + 1, MAVLink to 127.0.0.1:14640 + I (the
station's link), a second client on TCP 5762 + 10 I (ours here). GPS is used ~40 s after start;
SITL runs in real time, so tests share instances through module fixtures and stop what they
started (by process group).

The truth is SITL's SIM_STATE (the physics' own position: lat_int/lon_int [degE7], alt [m]
AMSL), the estimate the autopilot's GLOBAL_POSITION_INT, both asked for on the TCP link at
`TRUTH_RATE` and mapped into the fleet frame from `ORIGIN`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
import sitl_serve
from pymavlink import mavutil  # noqa: E402
from sitl_process import SitlProcess

from gcs.estimation.geodetic_frame import geodetic_to_fleet  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ARDU_DIR = ROOT.parent / "shared" / "arducopter-sitl"
RUN_ARDUCOPTER = ARDU_DIR / "run-arducopter"
SKIP_REASON = (
    f"ArduCopter SITL not found at {RUN_ARDUCOPTER} (it ships beside the repository on CI only)"
)
HOME = (47.397742, 8.545594)
"""run-arducopter's default home (lat, lon) [deg]."""
GROUND_AMSL = 488.1
"""[m] SITL's ground at the default home (AP_HOME's 488 m plus the frame's 0.1 m)."""
ORIGIN = (HOME[0], HOME[1], GROUND_AMSL)
METRE_EAST_DEG = 1.0 / (111_320.0 * np.cos(np.radians(HOME[0])))
"""[deg] of longitude per metre east at the home."""
TRUTH_RATE = 20.0
"""[Hz] SIM_STATE and GLOBAL_POSITION_INT asked for on the test's own link."""
HOVER_THRUST = 0.38
"""ArduCopter SITL's MOT_THST_HOVER (learnt; 0.38-0.39 seen)."""
MIN_SEPARATION = 0.5
"""[m] the swaps' min_separation, checked on the truth."""

COPTER_MODES = {
    0: "STABILIZE", 4: "GUIDED", 5: "LOITER", 9: "LAND", 17: "BRAKE", 20: "GUIDED_NOGPS",
}  # fmt: skip


def available() -> bool:
    return RUN_ARDUCOPTER.is_file()


class ArduCopter(SitlProcess):
    """One SITL instance in its own process group (SIGTERM, then SIGKILL).

    Args:
        instance: I: system id I + 1, station port 14640 + I, test port TCP 5762 + 10 I.
        work: Its working directory (eeprom, logs; its output goes to work/arducopter.log).
        east: Its home this far east of the default one [m].
    """

    def __init__(self, instance: int, work: Path, east: float = 0.0) -> None:
        self.instance = instance
        self.work = work
        home = f"{HOME[0]},{HOME[1] + east * METRE_EAST_DEG:.8f},488,0"
        super().__init__(
            [str(RUN_ARDUCOPTER), str(instance), str(work / "sitl")], work / "arducopter.log",
            {"AP_HOME": home},
        )

    @property
    def port(self) -> int:
        return 14640 + self.instance

    @property
    def system_id(self) -> int:
        return self.instance + 1


@dataclass(frozen=True)
class Sample:
    """Monotonic time [s], wall time [s since the epoch], fleet-frame position [m]."""

    t: float
    wall: float
    position: np.ndarray


class Observer:
    """The test's own link to one instance (TCP 5762 + 10 I), in a thread: SIM_STATE (truth),
    GLOBAL_POSITION_INT (the autopilot's estimate), its mode and armed flag from HEARTBEAT."""

    def __init__(self, instance: int, connect_timeout: float = 20.0) -> None:
        self.instance = instance
        self.truth: list[Sample] = []
        self.estimate: list[Sample] = []
        self.mode: int | None = None
        self.armed = False
        self.ekf_flags = 0
        self._stop = threading.Event()
        deadline = time.monotonic() + connect_timeout
        while True:  # the TCP server opens a moment after the process starts
            try:
                self._link = mavutil.mavlink_connection(
                    f"tcp:127.0.0.1:{5762 + 10 * instance}", source_system=250, retries=0
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        self._thread = threading.Thread(target=self._run, name=f"ardu{instance}", daemon=True)
        self._thread.start()

    def _ask_streams(self) -> None:
        for message, rate in ((108, TRUTH_RATE), (33, TRUTH_RATE), (193, 2.0)):
            self.command(511, message, 1e6 / rate)

    def command(self, command: int, *params: float) -> None:
        """A COMMAND_LONG to the autopilot, all 7 parameters given (0 for the unused)."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self._link.mav.command_long_send(self.instance + 1, 1, command, 0, *p)

    def set_mode(self, mode: int) -> None:
        self.command(176, 1, mode)

    def _run(self) -> None:
        asked = -1e9
        while not self._stop.is_set():
            if time.monotonic() - asked > 5.0:  # again, in case SITL came up after the first
                asked = time.monotonic()
                self._ask_streams()
            try:
                msg = self._link.recv_match(blocking=True, timeout=0.2)
            except Exception:
                if self._stop.is_set():
                    return
                time.sleep(0.1)
                continue
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "SIM_STATE" and msg.lat_int != 0:
                p = geodetic_to_fleet(msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt, ORIGIN)
                self.truth.append(Sample(time.monotonic(), time.time(), p))
            elif kind == "GLOBAL_POSITION_INT" and msg.lat != 0:
                p = geodetic_to_fleet(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, ORIGIN)
                self.estimate.append(Sample(time.monotonic(), time.time(), p))
            elif kind == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.autopilot == 3:
                self.mode = int(msg.custom_mode)
                self.armed = bool(msg.base_mode & 128)
            elif kind == "EKF_STATUS_REPORT":
                self.ekf_flags = int(msg.flags)

    @property
    def mode_name(self) -> str:
        return COPTER_MODES.get(self.mode, str(self.mode)) if self.mode is not None else "none"

    def height(self) -> float:
        """[m] above SITL's ground (truth)."""
        return float(self.truth[-1].position[2]) if self.truth else float("nan")

    def wait(self, condition: object, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():  # type: ignore[operator]
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"instance {self.instance}: {what} not within {timeout:g} s (mode "
                    f"{self.mode_name}, armed {self.armed}, height {self.height():.2f} m)"
                )
            time.sleep(0.2)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._link.close()


def between(samples: list[Sample], wall0: float, wall1: float) -> list[Sample]:
    return [s for s in samples if wall0 <= s.wall <= wall1]


def mean_position(samples: list[Sample], wall0: float, wall1: float) -> np.ndarray:
    """Mean position [m] over wall times [wall0, wall1] [s]."""
    chosen = between(samples, wall0, wall1)
    assert chosen, f"no sample between {wall0:.1f} and {wall1:.1f}"
    return np.mean([s.position for s in chosen], axis=0)


def min_separation(a: list[Sample], b: list[Sample], t0: float, t1: float) -> float:
    """Smallest distance [m] between two vehicles over monotonic [t0, t1], each of a's samples
    paired with b's nearest in time."""
    sa = [s for s in a if t0 <= s.t <= t1]
    sb = [s for s in b if t0 <= s.t <= t1]
    if not sa or not sb:
        return float("nan")
    tb = np.array([s.t for s in sb])
    pb = np.array([s.position for s in sb])
    return min(
        float(np.linalg.norm(s.position - pb[int(np.argmin(np.abs(tb - s.t)))])) for s in sa
    )


# --- serve and its log ------------------------------------------------------------------


def fleet_file(
    tmp: Path, vehicles: list[dict[str, Any]], station: Sequence[str] = (), **top: Any
) -> Path:
    return sitl_serve.fleet_file(tmp, vehicles, ORIGIN, MIN_SEPARATION, station, **top)


def vehicle(instance: int, goal: list[float], hover: float = HOVER_THRUST) -> dict[str, Any]:
    return {
        "url": f"udpin://0.0.0.0:{14640 + instance}",
        "system_id": instance + 1,
        "hover_thrust": hover,
        "goal": goal,
    }


def serve(path: Path, timeout: float) -> tuple[int, str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "serve", str(path)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )
    try:
        _, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return proc.returncode, err
