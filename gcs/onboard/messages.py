"""What the companions and the supervising station say to each other over zenoh.

`DroneReport` (key ``onboard/state/<drone>``): a companion's drone at one replan round: its
state propagated to the round's t0, its reference, whether it is planned, its link state, the
plan it flies and its braking envelope. Encoded as a JSON object, a NUL byte, then the flown
plan in the wire format's plan record (planner/protocol/wire.py), so that the plan that the
others' certificates take as committed is bit for bit the one flown.

`MissionOrder` (key ``onboard/mission``): the station's epoch (the wall-clock time [s, Unix] at
which station time is 0; companions' clocks are assumed synchronised by NTP, PTP or GPS) and
the fleet's mode, put again every `gcs.onboard.supervisor.ORDER_PERIOD` so that a companion
that starts or loses a message catches up.

Decoders raise `planner.exceptions.WireError` with what was wrong.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope
from planner.exceptions import ConfigurationError, WireError
from planner.protocol import wire
from planner.protocol.plan import Plan
from planner.protocol.zenoh_transport import DropLog

Array = npt.NDArray[np.float64]

VERSION = 2
"""2: `DroneReport.uncertainty` and `sent`."""
Mode = Literal["fly", "hold", "land"]
MODES: tuple[Mode, ...] = ("fly", "hold", "land")
ENVELOPE_FIELDS = ("delay", "horizontal_deceleration", "vertical_deceleration", "jerk", "spread")


@dataclass(frozen=True)
class DroneReport:
    """A companion's drone at a replan round (fleet frame, [m], [m/s], station time [s]).

    Attributes:
        drone: Its index in the fleet.
        round_id: The round (round k is read at station time k * replan_period; 0 the
            warm-up; -1 outside the flight: before the start, after the end).
        t: Station time of `position` and `velocity` (the round's t0).
        position: Shape (3,).
        velocity: Shape (3,).
        reference: Its target now, shape (3,).
        active: True while its station plans it (False: lost, in its failsafe, grounded).
        link: Its link state (`gcs.vehicles.session.LinkState` value).
        phase: Its companion's station state ("connecting", "preparing", "waiting" for the
            order, "flying", "finishing", "done", ...).
        flown: The plan it flies, or None.
        braking: Its failsafe's envelope as its autopilot adapter knows it, or None.
        replans: Replans of its station so far.
        deadline_misses: Of those, the ones that missed their deadline.
        order: The station's order it follows (None: none yet), so that a restarted
            station re-attaches to the flight in progress.
        uncertainty: [m] Its position estimate's error (1 sigma, 3-D: reported by its
            autopilot, else configured; gcs.estimation.margin): every pair with it keeps
            this much more separation, so that the pair holds on the truth.
        sent: [s, Unix] When its companion put it, by its clock (NaN: not put yet; the
            receivers' `gcs.onboard.clock_offsets` compare it with their own).
    """

    drone: int
    round_id: int
    t: float
    position: Array
    velocity: Array
    reference: Array
    active: bool
    link: str
    phase: str = ""
    flown: Plan | None = None
    braking: BrakingEnvelope | None = None
    replans: int = 0
    deadline_misses: int = 0
    order: MissionOrder | None = None
    uncertainty: float = 0.0
    sent: float = math.nan


def encode_report(report: DroneReport, fleet: str, sent: float | None = None) -> bytes:
    """`report` on the wire, put at wall time `sent` [s, Unix] (None: its own `sent`)."""
    sent = report.sent if sent is None else sent
    head: dict[str, Any] = {
        "v": VERSION, "fleet": fleet, "drone": report.drone, "round": report.round_id,
        "t": report.t, "position": [float(c) for c in report.position],
        "velocity": [float(c) for c in report.velocity],
        "reference": [float(c) for c in report.reference], "active": report.active,
        "link": report.link, "phase": report.phase, "replans": report.replans,
        "misses": report.deadline_misses, "uncertainty": report.uncertainty,
        "sent": sent if math.isfinite(sent) else None,
        "braking": None if report.braking is None else
        [getattr(report.braking, f) for f in ENVELOPE_FIELDS],
        "order": None if report.order is None else
        [report.order.epoch, report.order.mode, report.order.seq],
    }
    plan = b"" if report.flown is None else wire.encode_plan(wire.PlanReport(report.flown), fleet)
    return json.dumps(head, allow_nan=False).encode() + b"\0" + plan


def decode_report(data: bytes, fleet: str) -> DroneReport:
    """A companion's report; WireError naming what is wrong."""
    head_bytes, sep, plan_bytes = data.partition(b"\0")
    if not sep:
        raise WireError("malformed", "a drone report without its NUL separator")
    head = _json_object(head_bytes, "drone report")
    if head.get("v") != VERSION:
        raise WireError("version", f"drone report version {head.get('v')!r}, expected {VERSION}")
    if head.get("fleet") != fleet:
        raise WireError("fleet", f"drone report of fleet {head.get('fleet')!r}, not {fleet!r}")
    try:
        drone, round_id = _int(head, "drone", 0), _int(head, "round", -1)
        braking = head["braking"]
        envelope = None
        if braking is not None:
            envelope = BrakingEnvelope(*(_finite(v, "braking") for v in _list(braking, 5)))
        report = DroneReport(
            drone=drone, round_id=round_id, t=_finite(head["t"], "t"),
            position=_vector(head, "position"), velocity=_vector(head, "velocity"),
            reference=_vector(head, "reference"), active=_bool(head, "active"),
            link=str(head["link"]), phase=str(head.get("phase", "")), braking=envelope,
            replans=_int(head, "replans", 0),
            deadline_misses=_int(head, "misses", 0), order=_order(head.get("order")),
            uncertainty=_finite(head["uncertainty"], "uncertainty"),
            sent=math.nan if head["sent"] is None else _finite(head["sent"], "sent"),
        )
        if report.uncertainty < 0:
            raise ValueError(f"uncertainty = {report.uncertainty}: expected >= 0 [m]")
    except KeyError as e:
        raise WireError("malformed", f"drone report without key {e}") from e
    except (TypeError, ValueError, ConfigurationError) as e:
        raise WireError("malformed", f"drone report: {e}") from e
    if plan_bytes:
        plan = wire.decode_plan(plan_bytes, fleet).plan
        if plan.drone != drone:
            raise WireError("malformed", f"drone {drone}'s report carries drone "
                            f"{plan.drone}'s plan")
        report = DroneReport(**{**report.__dict__, "flown": plan})
    return report


def report_on(key: str, data: bytes, fleet: str, size: int) -> DroneReport:
    """The report put on `key` (``onboard/state/<drone>``) of a fleet of `size`; WireError
    unless it decodes and is that drone's."""
    report = decode_report(data, fleet)
    last = key.rsplit("/", 1)[-1]
    if not last.isdigit() or int(last) != report.drone or not 0 <= report.drone < size:
        raise WireError("malformed", f"report of drone {report.drone} on {key}")
    return report


def received_report(sample: Any, fleet: str, size: int, drops: DropLog) -> DroneReport | None:
    """A zenoh sample's report (`report_on`), or None with the drop counted in `drops`: the
    one way a subscriber takes reports, in zenoh's thread (nothing raises into it)."""
    key = str(sample.key_expr)
    try:
        return report_on(key, sample.payload.to_bytes(), fleet, size)
    except WireError as e:
        drops.drop(e.reason, f"{key}: {e}")
    except Exception as e:  # never into zenoh's thread
        drops.drop("malformed", f"{key}: {type(e).__name__}: {e}")
    return None


@dataclass(frozen=True)
class MissionOrder:
    """The supervising station's order.

    Attributes:
        epoch: [s] Unix time at which station time is 0 (the flight's start).
        mode: "fly" (fly the missions), "hold" (every vehicle holds where it is, its
            companion stops flying it) or "land".
        seq: Increases with every change of the order (a companion ignores an older one).
    """

    epoch: float
    mode: Mode = "fly"
    seq: int = 0


def encode_order(order: MissionOrder, fleet: str) -> bytes:
    return json.dumps({"v": VERSION, "fleet": fleet, "epoch": order.epoch, "mode": order.mode,
                       "seq": order.seq}, allow_nan=False).encode()


def decode_order(data: bytes, fleet: str) -> MissionOrder:
    """The station's order; WireError naming what is wrong."""
    head = _json_object(data, "mission order")
    if head.get("v") != VERSION or head.get("fleet") != fleet:
        raise WireError("fleet", f"mission order of version {head.get('v')!r}, fleet "
                        f"{head.get('fleet')!r}: expected {VERSION}, {fleet!r}")
    mode = head.get("mode")
    if mode not in MODES:
        raise WireError("malformed", f"mission order mode {mode!r}: expected one of {MODES}")
    try:
        return MissionOrder(_finite(head.get("epoch"), "epoch"), mode, _int(head, "seq", 0))
    except (TypeError, ValueError) as e:
        raise WireError("malformed", f"mission order: {e}") from e


def _order(value: object) -> MissionOrder | None:
    if value is None:
        return None
    epoch, mode, seq = _list(value, 3)
    if mode not in MODES or isinstance(seq, bool) or not isinstance(seq, int) or seq < 0:
        raise ValueError(f"order {value!r}: expected [epoch, mode, seq]")
    return MissionOrder(_finite(epoch, "order epoch"), mode, seq)


# --- checks ------------------------------------------------------------------------------------


def _json_object(data: bytes, what: str) -> dict[str, Any]:
    try:
        value = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as e:
        raise WireError("malformed", f"{what}: not JSON ({e})") from e
    if not isinstance(value, dict):
        raise WireError("malformed", f"{what}: a JSON {type(value).__name__}, not an object")
    return value


def _finite(value: object, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{key} = {value!r}: expected a finite number")
    return float(value)


def _int(head: dict[str, Any], key: str, least: int) -> int:
    value = head[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise ValueError(f"{key} = {value!r}: expected an integer >= {least}")
    return value


def _bool(head: dict[str, Any], key: str) -> bool:
    value = head[key]
    if not isinstance(value, bool):
        raise ValueError(f"{key} = {value!r}: expected true or false")
    return value


def _list(value: object, size: int) -> list[Any]:
    if not isinstance(value, list) or len(value) != size:
        raise ValueError(f"{value!r}: expected a list of {size} numbers")
    return value


def _vector(head: dict[str, Any], key: str) -> Array:
    return np.array([_finite(v, key) for v in _list(head[key], 3)])
