"""The zenoh wire format: what the ADMM messages, the replan request and the plans look like
as bytes. Compact, versioned and checked.

Every message is a 22-byte header and float64 arrays of shapes the header fixes (little endian):

    magic b"SG" | version u8 | kind u8 | fleet id u32 (CRC-32 of the fleet name) | round u32 |
    step u32 (the iteration; the plan's ADMM iterations) | sender u16 | receiver u16 |
    horizon N u16

`receiver` is NOBODY (0xFFFF) for broadcasts and copies, `sender` is STATION for the station's
request. Version 2 carries a sender's copies of an exchange as one COPIES message, each
receiver taking its own row (version 1's COPY, one copy to one receiver, kind 3, is gone).
Version 3's TRAJECTORY carries who converged (planner/admm/stopping.py) as bit masks, where version
2 carried a table of residuals. Version 4's REQUEST settings carry the flight area, `world`
(planner/world.py, `World.to_dict`: floor, ceiling, fence, speed limits, obstacles) and the
corridor; a version 3 agent would plan without them, so it is refused by the version check.
Version 5's REQUEST carries each vehicle's failsafe braking (`ReplanRequest.braking`); a
version 4 agent would certify plans without it.
The bodies, with N the horizon:

    HELLO       position (3) velocity (3) p_bar (N+1, 3) intent (N+1, 3)
    TRAJECTORY  positions (N, 3), then count u16, mask length B u16 (bytes), the count
                iterations u32, then count masks of B bytes each (little endian; bit j set
                when drone j's residual at that iteration was below the tolerance)
    COPIES      one sender's copies of one exchange, to several receivers: count u16, the
                receivers (count) u16 (ascending, unique), then per receiver w (N, 3) lam (N, 3)
    FINAL       positions (N+1, 3) velocities (N+1, 3) accelerations (N, 3)
    PLAN        a plan record (below), the agent's count of missing messages u32 and the
                time it spent iterating f64 [s]
    REQUEST     drones M u16, obstacles K u16, flags u8 (1 independent, 2 an iteration
                budget, 4 the topology, 8 the braking), budget f64 [s], t0 f64 [s], iteration
                budget f64 [s], planner settings (JSON, u16 length), positions/velocities/
                references (M, 3), adjacency (M, M) u8, active (M) u8, with the topology
                components (M) u16 and diameters (M) u16, obstacles (K, N+1, 3), then per
                drone u8 (1 when a flown plan follows) and its plan record, then with the
                braking per drone u8 (1 when an envelope follows) and the envelope: delay,
                horizontal and vertical deceleration, jerk, spread f64

    plan record: drone u16, round u32, horizon L u16, t0 f64, dt f64, candidate u8
                 (full/short/tail), certified u8, iterations u16, primal f64, dual f64,
                 positions (L+1, 3), velocities (L+1, 3), accelerations (L, 3)

`decode` raises `planner.exceptions.WireError` (with a one-word reason for the drop counters)
for anything else: another magic or version, an unknown kind, another fleet, a length or
horizon that does not fit, a NaN or infinity, values out of range.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import struct
import zlib
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope, PlannerConfig
from planner.exceptions import ConfigurationError, WireError
from planner.protocol.messages import Copies, Final, Hello, Message, Trajectory
from planner.protocol.plan import Obstacle, Plan, ReplanRequest
from planner.world import World

Array = npt.NDArray[np.float64]

VERSION = 5
MAGIC = b"SG"
HEADER = struct.Struct("<2sBBIIIHHH")
NOBODY = 0xFFFF
STATION = 0xFFFE

HELLO, TRAJECTORY, FINAL, PLAN, REQUEST, COPIES = 1, 2, 4, 5, 6, 7  # 3 was version 1's COPY
KIND_NAMES = {HELLO: "hello", TRAJECTORY: "trajectory", FINAL: "final", PLAN: "plan",
              REQUEST: "request", COPIES: "copies"}
CANDIDATES = ("full", "short", "tail")
INDEPENDENT, HAS_ITERATION_BUDGET, HAS_TOPOLOGY, HAS_BRAKING = 1, 2, 4, 8  # request flags
MAX_MASK_BYTES = 8192
"""A convergence mask's length bound: one bit per drone id (u16)."""


@functools.lru_cache(maxsize=64)
def fleet_id(fleet: str) -> int:
    """The header's fleet field: CRC-32 of the fleet name (UTF-8)."""
    return zlib.crc32(fleet.encode("utf-8"))


@dataclass(frozen=True)
class Header:
    kind: int
    fleet: int
    round_id: int
    step: int
    sender: int
    receiver: int
    horizon: int


@dataclass(frozen=True)
class PlanReport:
    """An agent's plan of one round, as the station receives it.

    Attributes:
        plan: The plan the drone is to fly.
        missing: Messages the agent waited for in that round that did not arrive.
        iterating: [s] from the agent's first iteration to its stop in that round.
    """

    plan: Plan
    missing: int = 0
    iterating: float = 0.0


@dataclass(frozen=True)
class RequestEnvelope:
    """A replan request as the station publishes it.

    Attributes:
        request: The request (its `flown` filled in: agents know only what it says).
        config: The planner settings the agents plan with.
        budget: [s] from the request's arrival by which the agents' plans must be sent.
    """

    request: ReplanRequest
    config: PlannerConfig
    budget: float


class _Writer:
    def __init__(self) -> None:
        self.parts: list[bytes] = []

    def pack(self, fmt: str, *values: object) -> None:
        self.parts.append(struct.pack("<" + fmt, *values))

    def array(self, a: npt.ArrayLike, shape: tuple[int, ...], dtype: str = "<f8") -> None:
        arr = np.asarray(a)
        if arr.shape != shape:
            raise WireError("shape", f"array of shape {arr.shape}, expected {shape}")
        self.parts.append(np.ascontiguousarray(arr, dtype=dtype).tobytes())

    def bytes(self) -> bytes:
        return b"".join(self.parts)


class _Reader:
    def __init__(self, data: bytes, offset: int) -> None:
        self.data = data
        self.offset = offset

    def unpack(self, fmt: str) -> tuple:
        s = struct.Struct("<" + fmt)
        if self.offset + s.size > len(self.data):
            raise WireError("shape", f"message ends at byte {len(self.data)}, expected more")
        out = s.unpack_from(self.data, self.offset)
        self.offset += s.size
        return out

    def array(self, shape: tuple[int, ...], dtype: str | np.dtype = "<f8") -> npt.NDArray:
        dt = np.dtype(dtype)
        count = math.prod(shape)  # (numpy's prod costs more than the read here)
        end = self.offset + count * dt.itemsize
        if end > len(self.data):
            raise WireError("shape", f"message ends at byte {len(self.data)}, expected {end}")
        arr = np.frombuffer(self.data, dtype=dt, count=count, offset=self.offset).reshape(shape)
        self.offset = end
        if dt.kind == "f" and not np.isfinite(arr).all():
            raise WireError("nan", "an array holds NaN or infinity")
        return arr.copy()  # owns its memory (the buffer is zenoh's)

    def finite(self, fmt: str) -> tuple:
        values = self.unpack(fmt)
        if not all(np.isfinite(v) for v in values):
            raise WireError("nan", "a value is NaN or infinity")
        return values

    def done(self) -> None:
        if self.offset != len(self.data):
            raise WireError("shape", f"{len(self.data) - self.offset} bytes past the message end")


def _header(kind: int, fleet: str, round_id: int, step: int, sender: int, receiver: int,
            horizon: int) -> bytes:
    return HEADER.pack(MAGIC, VERSION, kind, fleet_id(fleet), round_id, step, sender, receiver,
                       horizon)


def _settings(cfg: PlannerConfig) -> dict[str, object]:
    """The planner settings as JSON: every field, the world as `World.to_dict` says."""
    out: dict[str, object] = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)
                              if f.name != "world"}
    out["world"] = cfg.world.to_dict()
    return out


def _write_plan(w: _Writer, plan: Plan) -> None:
    n = plan.horizon
    w.pack("HIHddBBHdd", plan.drone, plan.round_id, n, plan.t0, plan.dt,
           CANDIDATES.index(plan.candidate), int(plan.certified), plan.iterations,
           plan.primal_residual, plan.dual_residual)
    w.array(plan.positions, (n + 1, 3))
    w.array(plan.velocities, (n + 1, 3))
    w.array(plan.accelerations, (n, 3))


def _read_plan(r: _Reader) -> Plan:
    drone, round_id, n = r.unpack("HIH")
    t0, dt = r.finite("dd")
    candidate, certified, iterations = r.unpack("BBH")
    primal, dual = r.finite("dd")
    if candidate >= len(CANDIDATES) or certified > 1 or n < 1 or dt <= 0:
        raise WireError("malformed", f"plan of drone {drone}: candidate {candidate}, "
                        f"certified {certified}, horizon {n}, dt {dt}")
    return Plan(drone, round_id, t0, dt, r.array((n + 1, 3)), r.array((n + 1, 3)),
                r.array((n, 3)), CANDIDATES[candidate], bool(certified), iterations, primal,
                dual)


def encode(msg: Message, fleet: str) -> bytes:
    """The bytes of an ADMM message of fleet `fleet`."""
    if isinstance(msg, Hello):
        n = msg.p_bar.shape[0] - 1
        w = _Writer()
        w.array(msg.position, (3,))
        w.array(msg.velocity, (3,))
        w.array(msg.p_bar, (n + 1, 3))
        w.array(msg.intent, (n + 1, 3))
        head = _header(HELLO, fleet, msg.round_id, 0, msg.sender, NOBODY, n)
    elif isinstance(msg, Trajectory):
        n = msg.positions.shape[0]
        w = _Writer()
        w.array(msg.positions, (n, 3))
        masks = [mask for _, mask in msg.converged]
        if any(mask < 0 for mask in masks):
            raise WireError("malformed", "a convergence mask is negative")
        size = (max(masks, default=0).bit_length() + 7) // 8
        if size > MAX_MASK_BYTES:
            raise WireError("malformed", f"a convergence mask of {size} bytes, at most "
                                         f"{MAX_MASK_BYTES} (one bit per drone id)")
        w.pack("HH", len(masks), size)
        w.array([s for s, _ in msg.converged], (len(masks),), "<u4")
        w.parts.extend(mask.to_bytes(size, "little") for mask in masks)
        head = _header(TRAJECTORY, fleet, msg.round_id, msg.iteration, msg.sender, NOBODY, n)
    elif isinstance(msg, Copies):
        count, n = len(msg.receivers), msg.w.shape[1]
        if count == 0 or any(a >= b for a, b in zip(msg.receivers, msg.receivers[1:])):
            raise WireError("malformed", f"copies to {msg.receivers}: not ascending and unique")
        w = _Writer()
        w.pack("H", count)
        w.array(msg.receivers, (count,), "<u2")
        w.array(np.stack([msg.w, msg.lam], axis=1), (count, 2, n, 3))
        head = _header(COPIES, fleet, msg.round_id, msg.iteration, msg.sender, NOBODY, n)
    else:
        n = msg.accelerations.shape[0]
        w = _Writer()
        w.array(msg.positions, (n + 1, 3))
        w.array(msg.velocities, (n + 1, 3))
        w.array(msg.accelerations, (n, 3))
        head = _header(FINAL, fleet, msg.round_id, 0, msg.sender, NOBODY, n)
    return head + w.bytes()


def encode_plan(report: PlanReport, fleet: str) -> bytes:
    """The bytes of an agent's plan for the station."""
    plan = report.plan
    w = _Writer()
    _write_plan(w, plan)
    w.pack("Id", report.missing, report.iterating)
    return _header(PLAN, fleet, plan.round_id, plan.iterations, plan.drone, STATION,
                   plan.horizon) + w.bytes()


def encode_request(envelope: RequestEnvelope, fleet: str) -> bytes:
    """The bytes of the station's replan request."""
    req, cfg = envelope.request, envelope.config
    m, n = req.size, cfg.horizon
    settings = json.dumps(_settings(cfg), separators=(",", ":")).encode("utf-8")
    topology = req.components is not None and req.diameters is not None
    flags = (INDEPENDENT * req.independent | HAS_ITERATION_BUDGET * (req.iteration_budget is
             not None) | HAS_TOPOLOGY * topology | HAS_BRAKING * (req.braking is not None))
    w = _Writer()
    w.pack("HHBddd", m, len(req.obstacles), flags, envelope.budget, req.t0,
           0.0 if req.iteration_budget is None else req.iteration_budget)
    w.pack("H", len(settings))
    w.parts.append(settings)
    for a in (req.positions, req.velocities, req.references):
        w.array(a, (m, 3))
    w.array(req.adjacency, (m, m), "u1")
    active = np.ones(m, bool) if req.active is None else req.active
    w.array(active, (m,), "u1")
    if req.components is not None and req.diameters is not None:
        w.array(req.components, (m,), "<u2")
        w.array(req.diameters, (m,), "<u2")
    for ob in req.obstacles:
        w.array(ob.positions, (n + 1, 3))
    flown = req.flown if req.flown is not None else (None,) * m
    for plan in flown:
        w.pack("B", int(plan is not None))
        if plan is not None:
            _write_plan(w, plan)
    if req.braking is not None:
        if len(req.braking) != m:
            raise WireError("shape", f"{len(req.braking)} braking envelopes for {m} drones")
        for env in req.braking:
            w.pack("B", int(env is not None))
            if env is not None:
                w.pack("5d", *(getattr(env, f.name) for f in dataclasses.fields(env)))
    return _header(REQUEST, fleet, req.round_id, 0, STATION, NOBODY, n) + w.bytes()


def decode_header(data: bytes, fleet: str) -> Header:
    """The header of `data`, checked (magic, version, kind, fleet)."""
    if len(data) < HEADER.size:
        raise WireError("shape", f"{len(data)} bytes, shorter than the {HEADER.size}-byte header")
    magic, version, kind, fid, round_id, step, sender, receiver, n = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireError("magic", f"magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise WireError("version", f"wire version {version}, this build speaks {VERSION}")
    if kind not in KIND_NAMES:
        raise WireError("kind", f"unknown kind {kind}")
    if fid != fleet_id(fleet):
        raise WireError("fleet", f"fleet id {fid:#x} is not fleet {fleet!r}")
    return Header(kind, fid, round_id, step, sender, receiver, n)


def decode(data: bytes, fleet: str, horizon: int | None = None) -> Message:
    """The ADMM message in `data`; its horizon must be `horizon` when given."""
    h = decode_header(data, fleet)
    n = h.horizon
    if horizon is not None and n != horizon:
        raise WireError("shape", f"horizon {n}, this fleet plans over {horizon}")
    if n < 1:
        raise WireError("shape", f"horizon {n}")
    r = _Reader(data, HEADER.size)
    msg: Message
    if h.kind == HELLO:
        msg = Hello(h.sender, h.round_id, r.array((3,)), r.array((3,)), r.array((n + 1, 3)),
                    r.array((n + 1, 3)))
    elif h.kind == TRAJECTORY:
        positions = r.array((n, 3))
        count, size = r.unpack("HH")
        if size > MAX_MASK_BYTES:
            raise WireError("shape", f"convergence masks of {size} bytes, at most "
                                     f"{MAX_MASK_BYTES}")
        iterations = r.array((count,), "<u4").tolist()
        masks = r.array((count, size), "u1")
        converged = tuple(
            (s, int.from_bytes(mask.tobytes(), "little")) for s, mask in zip(iterations, masks)
        )
        msg = Trajectory(h.sender, h.round_id, h.step, positions, converged)
    elif h.kind == COPIES:
        (count,) = r.unpack("H")
        receivers = tuple(int(j) for j in r.array((count,), "<u2"))
        if count == 0 or any(a >= b for a, b in zip(receivers, receivers[1:])):
            raise WireError("malformed", f"copies to {receivers}: not ascending and unique")
        table = r.array((count, 2, n, 3))
        msg = Copies(h.sender, h.round_id, h.step, receivers, table[:, 0], table[:, 1])
    elif h.kind == FINAL:
        msg = Final(h.sender, h.round_id, r.array((n + 1, 3)), r.array((n + 1, 3)),
                    r.array((n, 3)))
    else:
        raise WireError("kind", f"a {KIND_NAMES[h.kind]} where an ADMM message was expected")
    r.done()
    if h.receiver != NOBODY:
        raise WireError("malformed", f"a broadcast addressed to {h.receiver}")
    return msg


def decode_plan(data: bytes, fleet: str) -> PlanReport:
    """An agent's plan for the station."""
    h = decode_header(data, fleet)
    if h.kind != PLAN:
        raise WireError("kind", f"a {KIND_NAMES[h.kind]} where a plan was expected")
    r = _Reader(data, HEADER.size)
    plan = _read_plan(r)
    (missing,) = r.unpack("I")
    (iterating,) = r.finite("d")
    r.done()
    if (plan.drone, plan.round_id, plan.horizon) != (h.sender, h.round_id, h.horizon):
        raise WireError("malformed", "the plan record does not match its header")
    return PlanReport(plan, missing, iterating)


def decode_request(data: bytes, fleet: str) -> RequestEnvelope:
    """The station's replan request."""
    h = decode_header(data, fleet)
    if h.kind != REQUEST:
        raise WireError("kind", f"a {KIND_NAMES[h.kind]} where a request was expected")
    r = _Reader(data, HEADER.size)
    m, k, flags = r.unpack("HHB")
    budget, t0, iteration_budget = r.finite("ddd")
    (length,) = r.unpack("H")
    raw = bytes(r.array((length,), "u1"))
    try:
        settings = json.loads(raw.decode("utf-8"))
        if not isinstance(settings, dict):
            raise TypeError(f"a JSON object, not {type(settings).__name__}")
        world = World.from_dict(settings.pop("world", {}))
        config = PlannerConfig(**settings, world=world)
    except (UnicodeDecodeError, ValueError, TypeError, KeyError, ConfigurationError) as e:
        raise WireError("malformed", f"planner settings: {e}") from e
    n = config.horizon
    if n != h.horizon or budget < 0 or iteration_budget < 0 or flags >= 2 * HAS_BRAKING:
        raise WireError("malformed", f"horizon {h.horizon} / settings {n}, budget {budget}, "
                        f"iteration budget {iteration_budget}, flags {flags}")
    positions, velocities, references = (r.array((m, 3)) for _ in range(3))
    adjacency = r.array((m, m), "u1").astype(bool)
    active = r.array((m,), "u1").astype(bool)
    components = diameters = None
    if flags & HAS_TOPOLOGY:
        labels, hops = r.array((m,), "<u2"), r.array((m,), "<u2")
        if (labels >= m).any() or (hops >= max(m, 1)).any():
            raise WireError("malformed", "a component label or diameter beyond the fleet")
        components = tuple(int(c) for c in labels)
        diameters = tuple(int(d) for d in hops)
    obstacles = tuple(Obstacle(r.array((n + 1, 3))) for _ in range(k))
    flown: list[Plan | None] = []
    for j in range(m):
        (present,) = r.unpack("B")
        plan = _read_plan(r) if present else None
        if plan is not None and plan.drone != j:
            raise WireError("malformed", f"flown plan {j} is drone {plan.drone}'s")
        flown.append(plan)
    braking: tuple[BrakingEnvelope | None, ...] | None = None
    if flags & HAS_BRAKING:
        braking = tuple(_read_envelope(r, j) for j in range(m))
    r.done()
    request = ReplanRequest(
        h.round_id, t0, positions, velocities, references, adjacency, active, obstacles,
        tuple(flown), bool(flags & INDEPENDENT),
        iteration_budget if flags & HAS_ITERATION_BUDGET else None, components, diameters,
        braking,
    )
    return RequestEnvelope(request, config, budget)


def _read_envelope(r: _Reader, drone: int) -> BrakingEnvelope | None:
    (present,) = r.unpack("B")
    if present > 1:
        raise WireError("malformed", f"braking envelope of drone {drone}: flag {present}")
    if not present:
        return None
    values = r.finite("5d")
    try:
        return BrakingEnvelope(*values)
    except ConfigurationError as e:
        raise WireError("malformed", f"braking envelope of drone {drone}: {e}") from e
