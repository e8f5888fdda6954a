"""Braking envelopes measured, not assumed: what each autopilot's own failsafe flies when the
station's link is cut, from 0.5-2 m/s horizontally and vertically, on the truth.

For each kind (our simulator; PX4 SITL with SIH where ../shared/px4-sitl is; ArduCopter SITL
where ../shared/arducopter-sitl is) one vehicle is set up as the station sets it up (the
failsafe parameters below, read back), flown in a straight line at each speed with attitude +
thrust setpoints at 50 Hz by `braking_probe.Probe` (a minimal pymavlink station, none of the
station's code), and cut: no setpoint, no heartbeat. Prints one JSON line per run (truth and
the vehicle's own estimate: delay before braking, stopping distance, lateral spread,
overshoot, settle time) and one per kind with the fitted envelope (`braking_probe.fit_envelope`:
delay, horizontal and vertical deceleration for the PX4 jerk limit, spread), on the truth and
on the estimate.

    .venv/bin/python benchmarks/bench_braking.py [--kinds sim px4 arducopter]
        [--speeds 0.5 1 1.5 2] [--instance 3] [--repeat 1]

Real time: run it under the flight lock (`flock /tmp/swarm-flight.lock ...`).
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from braking_probe import (  # noqa: E402
    ArduTruth,
    BrakingRun,
    CallbackTruth,
    Probe,
    ProbeError,
    Px4Truth,
    Truth,
    analyse,
    fit_envelope,
)

ROOT = Path(__file__).resolve().parents[1]
PX4 = ROOT.parent / "shared" / "px4-sitl" / "run-px4"
ARDUCOPTER = ROOT.parent / "shared" / "arducopter-sitl" / "run-arducopter"
PX4_OFFBOARD = 6  # PX4 main mode OFFBOARD
COPTER_GUIDED = 4
JERK = 4.0
"""[m/s^3] PX4's MPC_JERK_AUTO, the jerk the envelopes are fitted with (ArduCopter's BRAKE is
not jerk-limited by a parameter of this name: the fit then only needs a bound)."""
ALTITUDE = 6.0
"""[m] take-off height above home."""


# --- the vehicles ---------------------------------------------------------------------------


class SimVehicle:
    """Our simulator: one vehicle hovering at ALTITUDE, stepped by a SimFleet in a thread."""

    def __init__(self, port: int) -> None:
        from sim.fleet import SimFleet, Spawn

        self.fleet = SimFleet([Spawn((0.0, 0.0, -ALTITUDE))], base_port=port)
        self._loop = asyncio.new_event_loop()
        self._ready = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="sim")
        self._thread.start()
        self._ready.wait(10.0)

    def _run(self) -> None:
        asyncio.set_event_loop(self._loop)
        self._loop.run_until_complete(self.fleet.start())
        self._ready.set()
        self._loop.run_forever()
        self._loop.run_until_complete(self.fleet.stop())

    def truth(self) -> Truth:
        physics = self.fleet.vehicles[0].physics
        return CallbackTruth(lambda: ((physics.x, physics.y, physics.z),
                                      (physics.vx, physics.vy, physics.vz)))

    def stop(self) -> None:
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(5.0)


class Sitl:
    """A PX4 or ArduCopter SITL instance in its own process group, stopped by `stop`."""

    def __init__(self, command: list[str], env: dict[str, str], log: Path) -> None:
        self.log = log
        self._out = open(log, "w")  # noqa: SIM115 (closed in stop)
        self.process = subprocess.Popen(command, stdout=self._out, stderr=subprocess.STDOUT,
                                        stdin=subprocess.DEVNULL, env={**os.environ, **env},
                                        start_new_session=True)

    def wait_text(self, text: str, timeout: float) -> None:
        end = time.monotonic() + timeout
        while text not in self.log.read_text(errors="replace"):
            if self.process.poll() is not None or time.monotonic() > end:
                raise ProbeError(f"no {text!r} in {self.log} within {timeout:g} s")
            time.sleep(0.5)

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(10.0)
            except subprocess.TimeoutExpired:
                os.killpg(self.process.pid, signal.SIGKILL)
                self.process.wait(5.0)
        self._out.close()


# --- set-ups (the parameters the station sets) ---------------------------------------------


def px4_setup(probe: Probe, loss_timeout: float) -> dict[str, float]:
    probe.request_rate(32, 50.0)
    got = {
        "COM_OF_LOSS_T": probe.set_param("COM_OF_LOSS_T", loss_timeout),
        "COM_OBL_RC_ACT": probe.set_param("COM_OBL_RC_ACT", 5, integer=True),
    }
    for name in ("MPC_ACC_HOR", "MPC_JERK_AUTO", "MPC_ACC_UP_MAX", "MPC_ACC_DOWN_MAX"):
        got[name] = probe.get_param(name)
    probe.hover = probe.get_param("MPC_THR_HOVER")
    probe.set_param("MIS_TAKEOFF_ALT", ALTITUDE)
    probe.idle(2.0)  # the navigator takes the new takeoff altitude a moment later
    return got


def px4_takeoff(probe: Probe, kind: str) -> None:
    if kind == "px4":
        probe.command(400, 1)
        probe.command(22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        probe.wait(lambda: bool(probe.p[2] < -(ALTITUDE - 0.3)), 40, "takeoff")
        probe.idle(2.0)


def ardupilot_setup(probe: Probe, loss_timeout: float) -> dict[str, float]:
    for message in (32, 33, 193):
        probe.request_rate(message, 50.0 if message != 193 else 2.0)
    got = {
        "GUID_OPTIONS": probe.set_param("GUID_OPTIONS", 8),
        "ATC_ANGLE_BOOST": probe.set_param("ATC_ANGLE_BOOST", 0),
        "GUID_TIMEOUT": probe.set_param("GUID_TIMEOUT", min(loss_timeout, 1.0)),
        "FS_GCS_ENABLE": probe.set_param("FS_GCS_ENABLE", 7),
        "FS_GCS_TIMEOUT": probe.set_param("FS_GCS_TIMEOUT", loss_timeout),
        "SYSID_MYGCS": probe.set_param("SYSID_MYGCS", 245),
    }
    probe.hover = probe.get_param("MOT_THST_HOVER")
    return got


def ardupilot_takeoff(probe: Probe) -> None:
    probe.wait(lambda: probe.mode is not None, 20, "heartbeat")
    end = time.monotonic() + 120
    while True:  # GPS is used ~40 s after start: GUIDED and arming are refused until then
        probe.link.mav.command_long_send(probe.sysid, 1, 176, 0, 1, COPTER_GUIDED, 0, 0, 0, 0, 0)
        probe.idle(1.0)
        if probe.mode == COPTER_GUIDED and probe.command(400, 1) == 0:
            break
        if time.monotonic() > end:
            raise ProbeError(f"ArduCopter would not arm in GUIDED: {probe.texts[-3:]}")
        probe.idle(2.0)
    probe.command(22, 0, 0, 0, 0, 0, 0, ALTITUDE)
    probe.wait(lambda: bool(probe.p[2] < -(ALTITUDE - 0.3)), 40, "takeoff")
    probe.idle(2.0)


# --- runs -----------------------------------------------------------------------------------


def directions(speeds: list[float], repeat: int) -> Iterator[np.ndarray]:
    """North and south alternately, then up and down alternately, at each speed."""
    for axis in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0])):
        sign = 1.0
        for speed in speeds:
            for _ in range(repeat):
                yield axis * sign * speed
                sign = -sign


def fly_runs(kind: str, probe: Probe, truth: Truth, speeds: list[float], repeat: int
             ) -> tuple[list[BrakingRun], list[BrakingRun]]:
    offboard_mode = COPTER_GUIDED if kind == "arducopter" else PX4_OFFBOARD
    is_offboard = ((lambda m: m == COPTER_GUIDED) if kind == "arducopter"
                   else (lambda m: (m >> 16) & 0xFF == PX4_OFFBOARD))
    on_truth, on_estimate = [], []
    for velocity in directions(speeds, repeat):
        start = probe.offboard(offboard_mode, is_offboard)
        cut = probe.run_line(start, velocity)
        probe.idle(8.0)
        run = analyse(truth.samples, cut, kind, probe.mode)
        est = analyse(probe.estimates, cut, kind + "-estimate", probe.mode)
        on_truth.append(run)
        on_estimate.append(est)
        print(json.dumps({"truth": run.as_dict(), "estimate": est.as_dict(),
                          "commanded_speed": float(np.linalg.norm(velocity)),
                          "trace": [[round(x, 3) for x in row] for row in run.trace]}),
              flush=True)
    return on_truth, on_estimate


def measure(kind: str, speeds: list[float], repeat: int, instance: int, loss_timeout: float,
            work: Path) -> dict[str, Any]:
    with contextlib.ExitStack() as stack:
        if kind == "sim":
            from gcs.ports import free_udp_ports

            port = free_udp_ports(1)
            vehicle = SimVehicle(port)
            stack.callback(vehicle.stop)
            truth = vehicle.truth().start()
            probe = Probe(f"udpin:127.0.0.1:{port}", 1, "px4", 0.5)
        elif kind == "px4":
            sitl = Sitl([str(PX4), str(instance), str(work / "px4")], {}, work / "px4.log")
            stack.callback(sitl.stop)
            sitl.wait_text("Ready for takeoff", 90)
            truth = Px4Truth(instance).start()
            probe = Probe(f"udpin:0.0.0.0:{14540 + instance}", instance + 1, "px4", 0.5)
        else:
            sitl = Sitl([str(ARDUCOPTER), str(instance), str(work / "ardu")], {},
                        work / "arducopter.log")
            stack.callback(sitl.stop)
            probe = Probe(f"udpin:0.0.0.0:{14640 + instance}", instance + 1, "ardupilot", 0.38)
            probe.wait(lambda: probe.mode is not None, 60, "heartbeat")
            truth = ArduTruth(instance).start()
        stack.callback(truth.close)
        probe.wait(lambda: probe.mode is not None, 20, "heartbeat")
        if kind == "arducopter":
            params = ardupilot_setup(probe, loss_timeout)
            ardupilot_takeoff(probe)
        else:
            params = px4_setup(probe, loss_timeout)
            px4_takeoff(probe, kind)
        print(json.dumps({"kind": kind, "parameters": params}), flush=True)
        on_truth, on_estimate = fly_runs(kind, probe, truth, speeds, repeat)
    return {
        "kind": kind,
        "parameters": params,
        "envelope_truth": fit_envelope(on_truth),
        "envelope_estimate": fit_envelope(on_estimate),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kinds", nargs="+", default=["sim", "px4", "arducopter"])
    parser.add_argument("--speeds", nargs="+", type=float, default=[0.5, 1.0, 1.5, 2.0])
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--instance", type=int, default=3)
    parser.add_argument("--loss-timeout", type=float, default=0.5,
                        help="COM_OF_LOSS_T / FS_GCS_TIMEOUT [s] (the station's)")
    args = parser.parse_args(argv)
    work = Path(tempfile.mkdtemp(prefix="bench-braking-"))
    for kind in args.kinds:
        if kind == "px4" and not PX4.is_file():
            print(json.dumps({"kind": kind, "skipped": f"no {PX4}"}))
            continue
        if kind == "arducopter" and not ARDUCOPTER.is_file():
            print(json.dumps({"kind": kind, "skipped": f"no {ARDUCOPTER}"}))
            continue
        print(json.dumps(measure(kind, args.speeds, args.repeat, args.instance,
                                 args.loss_timeout, work)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
