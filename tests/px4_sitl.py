"""Real PX4 SITL (../shared/px4-sitl, SIH physics) for integration tests: start instances, wait
until they are ready, record SIH's ground truth, stop them.

`run-px4 I` starts instance I: system id I + 1, MAVLink to 127.0.0.1:14540 + I, SIH's truth as
HIL_STATE_QUATERNION to 127.0.0.1:19410 + I. It is real time and takes ~20 s to be ready for
takeoff, so tests share instances through module fixtures and stop what they started.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402
from sitl_process import SitlProcess

from gcs.estimation.geodetic_frame import geodetic_to_fleet  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PX4_DIR = ROOT.parent / "shared" / "px4-sitl"
RUN_PX4 = PX4_DIR / "run-px4"
SKIP_REASON = f"PX4 SITL not found at {RUN_PX4} (it ships beside the repository on CI only)"
READY_TIMEOUT = 60.0
"""[s] for an instance to print "Ready for takeoff!"."""
HOME = (47.397742, 8.545594)
"""PX4's default home (lat, lon) [deg]."""
GROUND_AMSL = 489.4
"""[m] SIH's ground altitude at the default home (PX4_HOME_ALT 488 m plus SIH's offset)."""
ORIGIN = (HOME[0], HOME[1], GROUND_AMSL)
METRE_EAST_DEG = (8.54564714 - HOME[1]) / 4.0
"""[deg] of longitude per metre east at the default home (run-px4's 4 m example)."""
METRE_NORTH_DEG = 1.0 / 111_200.0
"""[deg] of latitude per metre north there (WGS84 at 47.4 deg: 111.2 km per degree)."""


def available() -> bool:
    return RUN_PX4.is_file()


class Px4(SitlProcess):
    """One PX4 SITL instance in its own process group (stopped with SIGTERM, then SIGKILL).

    Args:
        instance: PX4 instance number I (system id I + 1, MAVLink port 14540 + I).
        work: Its working directory (logs; PX4's stdout goes to work/px4.log).
        east: Its home this far east of the default one [m].
        north: And this far north [m].
    """

    def __init__(self, instance: int, work: Path, east: float = 0.0, north: float = 0.0) -> None:
        self.instance = instance
        self.work = work
        super().__init__(
            [str(RUN_PX4), str(instance), str(work / "px4")], work / "px4.log",
            {
                "PX4_HOME_LAT": f"{HOME[0] + north * METRE_NORTH_DEG:.8f}",
                "PX4_HOME_LON": f"{HOME[1] + east * METRE_EAST_DEG:.8f}",
            },
        )

    @property
    def port(self) -> int:
        return 14540 + self.instance

    def wait_ready(self, timeout: float = READY_TIMEOUT) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if "Ready for takeoff" in self.log_path.read_text(errors="replace"):
                return
            if self.process.poll() is not None:
                raise RuntimeError(f"PX4 {self.instance} exited: see {self.log_path}")
            time.sleep(0.5)
        raise RuntimeError(f"PX4 {self.instance} not ready after {timeout:g} s: {self.log_path}")


@dataclass(frozen=True)
class TruthSample:
    """SIH's true state: monotonic time [s], wall time [s since the epoch], fleet-frame
    position [m] (ORIGIN, x N y E z up), and horizontal velocity [m/s] (north, east: SIH's
    own, steadier than differences of receive times on a loaded machine)."""

    t: float
    wall: float
    position: np.ndarray
    velocity: tuple[float, float] = (float("nan"), float("nan"))


class Truth:
    """Records SIH's HIL_STATE_QUATERNION of one instance (a thread on 127.0.0.1:19410 + I)."""

    def __init__(self, instance: int) -> None:
        import socket

        self.samples: list[TruthSample] = []
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 19410 + instance))
        self._sock.settimeout(0.2)
        self._stop = threading.Event()
        self._codec = mavlink.MAVLink(None)
        self._codec.robust_parsing = True
        self._thread = threading.Thread(target=self._run, name=f"truth{instance}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            try:
                messages = self._codec.parse_buffer(data) or []
            except Exception:
                continue
            for msg in messages:
                if msg.get_type() == "HIL_STATE_QUATERNION" and msg.lat != 0:
                    p = geodetic_to_fleet(msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3, ORIGIN)
                    v = (msg.vx * 0.01, msg.vy * 0.01)  # [cm/s] NED
                    self.samples.append(TruthSample(time.monotonic(), time.time(), p, v))

    def latest(self) -> np.ndarray:
        return self.samples[-1].position

    def speed(self, window: float = 0.5) -> float:
        """Largest horizontal speed [m/s] over the last `window` s (inf before there is one)."""
        if not self.samples or self.samples[-1].t - self.samples[0].t < window:
            return float("inf")
        recent = self.between(self.samples[-1].t - window, self.samples[-1].t)
        return max(float(np.hypot(*s.velocity)) for s in recent)

    def between(self, t0: float, t1: float) -> list[TruthSample]:
        return [s for s in self.samples if t0 <= s.t <= t1]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        self._sock.close()


def min_separation(a: Truth, b: Truth, t0: float, t1: float) -> float:
    """Smallest distance [m] between two vehicles' truth over [t0, t1], each of a's samples
    paired with b's nearest in time."""
    sa, sb = a.between(t0, t1), b.between(t0, t1)
    if not sa or not sb:
        return float("nan")
    tb = np.array([s.t for s in sb])
    pb = np.array([s.position for s in sb])
    best = float("inf")
    for s in sa:
        k = int(np.argmin(np.abs(tb - s.t)))
        best = min(best, float(np.linalg.norm(s.position - pb[k])))
    return best


def mean_position(truth: Truth, wall0: float, wall1: float) -> np.ndarray:
    """Mean true position [m] over wall times [wall0, wall1] [s]."""
    return np.mean([s.position for s in truth.samples if wall0 <= s.wall <= wall1], axis=0)
