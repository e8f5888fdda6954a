"""Measure what a vehicle's own failsafe flies when the station's link is cut, on its truth.

A `Probe` is a minimal ground station of its own (pymavlink, no swarm-gcs station code, so the
measurement does not share what it measures): it sets the failsafe parameters, takes off,
flies a straight line at a given velocity with attitude + thrust setpoints at 50 Hz (feedback
on the autopilot's own estimate, as the station flies), and then cuts the link as the
station's loss would: no setpoint and no heartbeat any more. The vehicle's truth (our
simulator's physics, PX4 SIH's HIL_STATE_QUATERNION, ArduCopter SITL's SIM_STATE) is recorded
by a `Truth` reader; `analyse` turns the trace after the cut into a `BrakingRun` (delay before
braking starts, stopping distance, lateral spread, overshoot, settle time) and `fit_envelope`
fits the envelope the planner can use to a set of runs.

Frames: NED [m], [m/s] inside (MAVLink's); `BrakingRun` distances are along / across the
velocity at the cut.
"""

from __future__ import annotations

import math
import os
import socket
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from flightmath.attitude import GRAVITY, attitude_from_acceleration, normalised_thrust  # noqa: E402
from flightmath.quaternion import quaternion_from_euler  # noqa: E402

Array = np.ndarray

STATION_SYSTEM_ID = 245
STATION_COMPONENT_ID = 190
RATE = 50.0
"""[Hz] setpoints."""
HEARTBEAT_PERIOD = 0.1
"""[s] the probe's GCS heartbeats (the station's streamer sends them this often too)."""
KP, KD = 2.0, 2.5
"""Feedback gains of the probe's tracking law [1/s^2], [1/s]."""
MAX_ACC = 3.0
"""[m/s^2] per axis."""
RAMP_ACC = 1.0
"""[m/s^2] the probe accelerates to the run's speed at this."""
CRUISE = 1.5
"""[s] at the run's speed before the cut."""
AFTER_CUT = 8.0
"""[s] recorded after the cut."""
REST_SPEED = 0.05
"""[m/s] at rest."""
SETTLED = 0.05
"""[m] settled: within this of where it comes to rest, for good."""
BRAKING_ONSET = 0.3
"""[m/s^2] braking has started once the deceleration along the motion exceeds this."""


# --- truth ----------------------------------------------------------------------------------


@dataclass
class TruthSample:
    t: float  # monotonic [s]
    p: Array  # NED [m], from a fixed local origin
    v: Array  # NED [m/s]


class Truth:
    """A thread that records one vehicle's true state (subclasses say where from)."""

    def __init__(self) -> None:
        self.samples: list[TruthSample] = []
        self._stop = threading.Event()
        self._origin: tuple[float, float, float] | None = None
        self._thread = threading.Thread(target=self._run, daemon=True, name="truth")

    def start(self) -> Truth:
        self._thread.start()
        return self

    def _ned(self, lat: float, lon: float, alt: float) -> Array:
        if self._origin is None:
            self._origin = (lat, lon, alt)
        lat0, lon0, alt0 = self._origin
        north = math.radians(lat - lat0) * 6_378_137.0
        east = math.radians(lon - lon0) * 6_378_137.0 * math.cos(math.radians(lat0))
        return np.array([north, east, -(alt - alt0)])

    def add(self, p: Array, v: Array) -> None:
        self.samples.append(TruthSample(time.monotonic(), p, v))

    def _run(self) -> None:
        raise NotImplementedError

    def latest(self) -> TruthSample | None:
        return self.samples[-1] if self.samples else None

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)


class Px4Truth(Truth):
    """SIH's HIL_STATE_QUATERNION on UDP 127.0.0.1:19410 + instance."""

    def __init__(self, instance: int) -> None:
        super().__init__()
        from pymavlink.dialects.v20 import common as mavlink

        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", 19410 + instance))
        self._sock.settimeout(0.2)
        self._codec = mavlink.MAVLink(None)
        self._codec.robust_parsing = True

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(4096)
            except (TimeoutError, OSError):
                continue
            try:
                messages = self._codec.parse_buffer(data) or []
            except Exception:
                continue
            for m in messages:
                if m.get_type() == "HIL_STATE_QUATERNION" and m.lat != 0:
                    p = self._ned(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
                    self.add(p, np.array([m.vx, m.vy, m.vz]) * 0.01)
        self._sock.close()


class ArduTruth(Truth):
    """ArduCopter SITL's SIM_STATE on its second link (TCP 5762 + 10 instance)."""

    def __init__(self, instance: int, timeout: float = 30.0) -> None:
        super().__init__()
        deadline = time.monotonic() + timeout
        while True:
            try:
                self._link = mavutil.mavlink_connection(
                    f"tcp:127.0.0.1:{5762 + 10 * instance}", source_system=250, retries=0
                )
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        self.instance = instance

    def _run(self) -> None:
        asked = -1e9
        while not self._stop.is_set():
            if time.monotonic() - asked > 5.0:
                asked = time.monotonic()
                self._link.mav.command_long_send(self.instance + 1, 1, 511, 0, 108, 1e6 / 50,
                                                 0, 0, 0, 0, 0)
            try:
                m = self._link.recv_match(type="SIM_STATE", blocking=True, timeout=0.2)
            except Exception:
                time.sleep(0.1)
                continue
            if m is not None and m.lat_int != 0:
                p = self._ned(m.lat_int * 1e-7, m.lon_int * 1e-7, m.alt)
                self.add(p, np.array([m.vn, m.ve, m.vd]))
        self._link.close()


class CallbackTruth(Truth):
    """Truth read from a callable (our simulator, in this process) at `rate` [Hz]."""

    def __init__(self, read: Callable[[], tuple[Array, Array]], rate: float = 100.0) -> None:
        super().__init__()
        self._read = read
        self._period = 1.0 / rate

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            p, v = self._read()
            self.add(np.asarray(p, float), np.asarray(v, float))


# --- the probe ------------------------------------------------------------------------------


class ProbeError(RuntimeError):
    pass


class Probe:
    """One vehicle driven over MAVLink by pymavlink.

    Args:
        url: pymavlink connection, e.g. "udpin:0.0.0.0:14540".
        system_id: The vehicle's system id.
        kind: "px4" (our simulator too) or "ardupilot".
        hover_thrust: Normalised hover thrust for the attitude targets.
    """

    def __init__(self, url: str, system_id: int, kind: str, hover_thrust: float) -> None:
        self.link = mavutil.mavlink_connection(
            url, source_system=STATION_SYSTEM_ID, source_component=STATION_COMPONENT_ID
        )
        self.sysid = system_id
        self.kind = kind
        self.hover = hover_thrust
        self.mode: int | None = None
        self.armed = False
        self.p = np.full(3, np.nan)
        self.v = np.full(3, np.nan)
        self.params: dict[str, float] = {}
        self.acks: dict[int, int] = {}
        self.texts: list[str] = []
        self._last_heartbeat = 0.0
        self.silent = False  # the cut: nothing is sent
        self.estimates: list[TruthSample] = []  # its own LOCAL_POSITION_NED, as received

    # -- plumbing --
    def pump(self) -> None:
        while True:
            m = self.link.recv_match(blocking=False)
            if m is None:
                return
            if m.get_srcSystem() != self.sysid:
                continue
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.get_srcComponent() == 1:
                self.mode = int(m.custom_mode)
                self.armed = bool(m.base_mode & 128)
            elif kind == "LOCAL_POSITION_NED":
                self.p = np.array([m.x, m.y, m.z])
                self.v = np.array([m.vx, m.vy, m.vz])
                self.estimates.append(TruthSample(time.monotonic(), self.p, self.v))
                if len(self.estimates) > 20_000:
                    del self.estimates[:5000]
            elif kind == "PARAM_VALUE":
                name = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
                value = float(m.param_value)
                if m.param_type == mavutil.mavlink.MAV_PARAM_TYPE_INT32 and self.kind == "px4":
                    value = float(struct.unpack("<i", struct.pack("<f", m.param_value))[0])
                self.params[name.rstrip("\x00")] = value
            elif kind == "COMMAND_ACK":
                self.acks[int(m.command)] = int(m.result)
            elif kind == "STATUSTEXT":
                self.texts.append(str(m.text))

    def tick(self) -> None:
        """Read what came and send the heartbeat when due (unless cut)."""
        self.pump()
        now = time.monotonic()
        if not self.silent and now - self._last_heartbeat > HEARTBEAT_PERIOD:
            self._last_heartbeat = now
            self.link.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS,
                                         mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def idle(self, seconds: float) -> None:
        """Only read (and heartbeat, unless cut) for `seconds`."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.tick()
            time.sleep(0.02)

    def wait(self, condition: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            if time.monotonic() > deadline:
                raise ProbeError(f"{what}: not within {timeout:g} s (mode {self.mode}, armed "
                                 f"{self.armed}, last texts {self.texts[-3:]})")
            self.tick()
            time.sleep(0.02)

    def command(self, command: int, *params: float, timeout: float = 5.0) -> int:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self.acks.pop(command, None)
        self.link.mav.command_long_send(self.sysid, 1, command, 0, *p)
        self.wait(lambda: command in self.acks, timeout, f"COMMAND_ACK of {command}")
        return self.acks[command]

    def get_param(self, name: str, timeout: float = 5.0) -> float:
        self.params.pop(name, None)
        for _ in range(3):
            self.link.mav.param_request_read_send(self.sysid, 1, name.encode(), -1)
            try:
                self.wait(lambda: name in self.params, timeout / 3, f"PARAM_VALUE {name}")
                return self.params[name]
            except ProbeError:
                continue
        raise ProbeError(f"parameter {name} not answered")

    def set_param(self, name: str, value: float, integer: bool = False) -> float:
        """Set and read back (PX4's integers byte-wise)."""
        kind = (mavutil.mavlink.MAV_PARAM_TYPE_INT32 if integer
                else mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
        raw = float(value)
        if integer and self.kind == "px4":
            raw = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        self.params.pop(name, None)
        self.link.mav.param_set_send(self.sysid, 1, name.encode(), raw, kind)
        self.wait(lambda: name in self.params, 5.0, f"PARAM_VALUE {name} after set")
        return self.params[name]

    def request_rate(self, message: int, hz: float) -> None:
        self.link.mav.command_long_send(self.sysid, 1, 511, 0, message, 1e6 / hz, 0, 0, 0, 0, 0)

    # -- flight --
    def send_acceleration(self, a_ned: Array) -> None:
        """One attitude + thrust setpoint for the NED acceleration `a_ned` [m/s^2]."""
        if self.silent:
            return
        a_up = np.array([a_ned[0], a_ned[1], -a_ned[2]])
        att = attitude_from_acceleration(a_up, 0.0)
        q = quaternion_from_euler(att.roll, att.pitch, 0.0)
        thrust = normalised_thrust(att.thrust, self.hover)
        self.link.mav.set_attitude_target_send(0, self.sysid, 1, 0b0000_0111, q, 0, 0, 0,
                                               float(min(max(thrust, 0.0), 1.0)))

    def hold_at(self, target: Array, seconds: float,
                until: Callable[[], bool] | None = None) -> None:
        """Fly to `target` (NED) and hold it for `seconds` (or until `until()`, at most that
        long) with the tracking law."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self._track(target, np.zeros(3), np.zeros(3))
            if until is not None and until():
                return
        if until is not None:
            raise ProbeError(f"not within {seconds:g} s (mode {self.mode}, texts "
                             f"{self.texts[-3:]})")

    def offboard(self, custom_mode: int, is_offboard: Callable[[int], bool]) -> Array:
        """Hold where it is, streaming; switch to the offboard mode (`custom_mode`, PX4 main
        mode 6, ArduCopter GUIDED 4); hold there 2 s more. Returns the hold point (NED)."""
        self.silent = False
        self.wait(lambda: bool(np.all(np.isfinite(self.p))), 5.0, "a position")
        here = self.p.copy()
        self.hold_at(here, 0.5)
        self.link.mav.command_long_send(self.sysid, 1, 176, 0, 1, custom_mode, 0, 0, 0, 0, 0)
        self.hold_at(here, 5.0, until=lambda: self.mode is not None and is_offboard(self.mode))
        self.hold_at(here, 2.0)
        return here

    def velocity(self) -> Array:
        """The velocity from the last 0.2 s of positions (PX4 SITL's EKF velocity wanders
        0.2-0.9 m/s off while its positions are right: the station corrects it the same way,
        gcs.estimation.velocity_bias), the reported one until there are enough."""
        recent = [e for e in self.estimates[-40:] if e.t > time.monotonic() - 0.25]
        if len(recent) < 5 or recent[-1].t - recent[0].t < 0.1:
            return self.v
        return (recent[-1].p - recent[0].p) / (recent[-1].t - recent[0].t)

    def _track(self, p_ref: Array, v_ref: Array, a_ref: Array) -> None:
        self.tick()
        if np.all(np.isfinite(self.p)):
            a = a_ref + KP * (p_ref - self.p) + KD * (v_ref - self.velocity())
            self.send_acceleration(np.clip(a, -MAX_ACC, MAX_ACC))
        time.sleep(1.0 / RATE)

    def run_line(self, start: Array, velocity: Array) -> float:
        """From rest at `start`, accelerate at RAMP_ACC to `velocity` (NED [m/s]), cruise
        `CRUISE` s, then cut: returns the monotonic time of the last setpoint sent."""
        speed = float(np.linalg.norm(velocity))
        u = velocity / speed
        ramp = speed / RAMP_ACC
        t0 = time.monotonic()
        while True:
            t = time.monotonic() - t0
            if t >= ramp + CRUISE:
                break
            if t < ramp:
                p_ref = start + u * 0.5 * RAMP_ACC * t * t
                v_ref, a_ref = u * RAMP_ACC * t, u * RAMP_ACC
            else:
                p_ref = start + u * (0.5 * RAMP_ACC * ramp * ramp + speed * (t - ramp))
                v_ref, a_ref = velocity, np.zeros(3)
            self._track(p_ref, v_ref, a_ref)
        cut = time.monotonic()
        self.silent = True
        return cut


# --- analysis -------------------------------------------------------------------------------


@dataclass(frozen=True)
class BrakingRun:
    """What the failsafe flew after one cut.

    Attributes:
        kind: Autopilot kind.
        axis: "horizontal" or "vertical".
        speed: [m/s] true speed at the cut.
        delay: [s] from the cut to the braking onset (deceleration along the motion above
            BRAKING_ONSET).
        delay_distance: [m] flown along the motion during the delay.
        stop_distance: [m] farthest along the motion from the cut point.
        overshoot: [m] that farthest point beyond where it comes to rest.
        lateral: [m] farthest across the motion.
        settle: [s] from the cut until within SETTLED of its rest point for good and at rest.
        peak_deceleration: [m/s^2] largest deceleration along the motion (0.1 s smoothing).
        mode_after: The vehicle's custom mode after the cut (what its failsafe chose).
        trace: (t [s] since the cut, along [m], across [m]) samples, for the fit.
    """

    kind: str
    axis: str
    speed: float
    delay: float
    delay_distance: float
    stop_distance: float
    overshoot: float
    lateral: float
    settle: float
    peak_deceleration: float
    mode_after: int | None
    trace: tuple[tuple[float, float, float], ...] = ()

    def as_dict(self) -> dict[str, Any]:
        return {k: (round(v, 4) if isinstance(v, float) else v) for k, v in asdict(self).items()
                if k != "trace"}


def analyse(samples: list[TruthSample], cut: float, kind: str, mode_after: int | None
            ) -> BrakingRun:
    """The `BrakingRun` of the truth `samples` around a cut at monotonic time `cut` [s]."""
    ts = np.array([s.t for s in samples])
    ps = np.array([s.p for s in samples])
    vs = np.array([s.v for s in samples])
    k0 = int(np.searchsorted(ts, cut))
    if k0 >= len(ts) - 10:
        raise ProbeError("no truth after the cut")
    after = slice(k0, len(ts))
    t = ts[after] - cut
    v0 = vs[k0]
    p = ps[after] - (ps[k0] - v0 * t[0])  # from where it was at the cut itself
    v = vs[after]
    u = v0 / max(float(np.linalg.norm(v0)), 1e-9)
    along = p @ u
    across = np.linalg.norm(p - np.outer(along, u), axis=1)
    speed_along = v @ u
    # deceleration along the motion, 0.1 s differences
    lag = max(1, int(round(0.1 / max(float(np.median(np.diff(t))), 1e-3))))
    dec = -(speed_along[lag:] - speed_along[:-lag]) / (t[lag:] - t[:-lag])
    onset = np.argmax(dec > BRAKING_ONSET) if np.any(dec > BRAKING_ONSET) else len(dec) - 1
    delay = float(t[onset])
    rest = p[-1]
    farthest = int(np.argmax(along))
    dist_to_rest = np.linalg.norm(p - rest, axis=1)
    speeds = np.linalg.norm(v, axis=1)
    unsettled = np.nonzero((dist_to_rest > SETTLED) | (speeds > REST_SPEED))[0]
    settle = float(t[unsettled[-1]]) if len(unsettled) else 0.0
    axis = "vertical" if abs(u[2]) > 0.7 else "horizontal"
    return BrakingRun(
        kind=kind, axis=axis, speed=float(np.linalg.norm(v0)), delay=delay,
        delay_distance=float(along[onset]), stop_distance=float(along[farthest]),
        overshoot=float(along[farthest] - rest @ u), lateral=float(across.max()),
        settle=settle, peak_deceleration=float(dec.max()), mode_after=mode_after,
        trace=tuple(zip(t.tolist(), along.tolist(), across.tolist()))[::2],
    )


def model_along(t: Array, speed: float, delay: float, deceleration: float, jerk: float
                ) -> Array:
    """[m] the envelope model's distance along the motion at times `t` [s] after the cut, from
    `speed` [m/s] with nothing held: `delay` at speed, then the deceleration ramps up at `jerk`
    [m/s^3] to `deceleration` [m/s^2] and is held to rest (BrakingEnvelope's semantics)."""
    t = np.asarray(t, float)
    v0, a, j = speed, deceleration, jerk
    tau = np.maximum(t - delay, 0.0)
    ramp = a / j
    if v0 <= a * a / (2.0 * j):  # at rest before the full deceleration is reached
        end = math.sqrt(2.0 * v0 / j)
        tr = np.minimum(tau, end)
        braking = v0 * tr - j * tr**3 / 6.0
    else:
        s1 = v0 * ramp - j * ramp**3 / 6.0
        v1 = v0 - a * a / (2.0 * j)
        tr = np.minimum(tau, ramp)
        t2 = np.clip(tau - ramp, 0.0, v1 / a)
        braking = np.where(tau <= ramp, v0 * tr - j * tr**3 / 6.0,
                           s1 + v1 * t2 - 0.5 * a * t2 * t2)
    return v0 * np.minimum(t, delay) + braking


def model_stop_distance(speed: float, delay: float, deceleration: float, jerk: float) -> float:
    """[m] where the model comes to rest."""
    t_stop = delay + deceleration / jerk + speed / deceleration + 1.0
    return float(model_along(np.array([t_stop]), speed, delay, deceleration, jerk)[0])


def envelope_error(runs: list[BrakingRun], delay: float, deceleration: float, jerk: float,
                   across: bool = True) -> float:
    """[m] how far `runs` leave the envelope (delay, deceleration, jerk) as the planner's
    certificate bounds it: until `delay` the model's motion (speed held, nothing commanded
    in a steady run), after it the braking capsule from where the model is then, U ahead
    (the model's stopping distance), nothing behind; with `across`, any distance across the
    motion is outside too."""
    worst = 0.0
    for r in runs:
        tr = np.asarray(r.trace)
        t, along = tr[:, 0], tr[:, 1]
        start = r.speed * delay
        end = model_stop_distance(r.speed, delay, deceleration, jerk)
        early = t <= delay
        out = np.where(early, np.abs(along - r.speed * t),
                       np.maximum(np.maximum(start - along, along - end), 0.0))
        side = tr[:, 2] if across else 0.0
        worst = max(worst, float(np.max(np.hypot(out, side))))
    return worst


def fit_envelope(runs: list[BrakingRun], jerk: float | None = None,
                 tolerance: float = 0.1) -> dict[str, Any]:
    """The tightest envelope of `runs` in the certificate's terms (`envelope_error`): among
    (delay, deceleration, jerk) whose error along the motion is at most `tolerance` [m] (or
    the least reachable one), the one with the shortest capsules (the sum over the runs of the
    model's stopping distance: what the planner keeps clear). Fitted per axis and for both
    axes with one delay and one jerk (the planner's `BrakingEnvelope` has one of each);
    `spread` is then the error with the runs' distance across the motion counted too."""
    jerks = [jerk] if jerk is not None else [0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0]
    groups = {a: [r for r in runs if r.axis == a and r.trace] for a in ("horizontal", "vertical")}
    groups = {a: g for a, g in groups.items() if g}
    # per axis, per (jerk, delay): every deceleration's (along error, capsule cost)
    table: dict[str, dict[tuple[float, float], list[tuple[float, float, float]]]] = {}
    for axis, chosen in groups.items():
        table[axis] = {}
        for j in jerks:
            for delay in np.round(np.arange(0.3, 1.2, 0.01), 2):
                table[axis][(j, float(delay))] = [
                    (envelope_error(chosen, float(delay), float(dec), j, across=False),
                     sum(model_stop_distance(r.speed, float(delay), float(dec), j)
                         for r in chosen), float(dec))
                    for dec in np.arange(0.25, 6.01, 0.25)
                ]

    def pick(axes: list[str]) -> dict[str, Any]:
        least = max(min(e for rows in table[a].values() for e, _, _ in rows) for a in axes)
        bound = max(least + 0.01, tolerance)
        best: tuple[float, float, float, dict[str, float]] | None = None
        for key in table[axes[0]]:
            decs: dict[str, float] = {}
            cost = 0.0
            for a in axes:
                fits = [(c, d) for e, c, d in table[a][key] if e <= bound]
                if not fits:
                    break
                c, d = min(fits)
                decs[a], cost = d, cost + c
            else:
                if best is None or cost < best[0]:
                    best = (cost, key[0], key[1], decs)
        assert best is not None
        _, j, delay, decs = best
        chosen: dict[str, Any] = {"delay": delay, "jerk": j, **decs}
        chosen["along_error"] = round(max(
            envelope_error(groups[a], delay, decs[a], j, across=False) for a in axes), 3)
        chosen["spread"] = round(max(envelope_error(groups[a], delay, decs[a], j) for a in axes),
                                 3)
        chosen["stop_at_2_m_s"] = {a: round(model_stop_distance(2.0, delay, decs[a], j), 2)
                                   for a in axes}
        return chosen

    out: dict[str, Any] = {"runs": len(runs), "both": pick(list(groups))}
    for axis in groups:
        out[axis] = pick([axis])
    return out


def hover_thrust_of(kind: str, probe: Probe) -> float:
    """The vehicle's own hover thrust parameter (PX4 MPC_THR_HOVER, ArduCopter MOT_THST_HOVER)."""
    return probe.get_param("MOT_THST_HOVER" if kind == "ardupilot" else "MPC_THR_HOVER")


def gravity() -> float:
    return GRAVITY
