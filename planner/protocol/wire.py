"""The station's side of the zenoh wire format: the replan request and the agents' plans as
bytes, in the frame every message shares (planner/protocol/wire_frame.py: header, version,
checks; the agents' ADMM messages: planner/protocol/wire_messages.py). With N the horizon:

    PLAN        a plan record (below), the agent's count of missing messages u32 and the
                time it spent iterating f64 [s]
    REQUEST     drones M u16, obstacles K u16, flags u8 (1 independent, 2 an iteration
                budget, 4 the topology, 8 the braking, 16 the margins), budget f64 [s], t0
                f64 [s], iteration budget f64 [s], planner settings (JSON, u16 length),
                positions/velocities/references (M, 3), adjacency (M, M) u8, active (M) u8,
                with the topology components (M) u16 and diameters (M) u16, obstacles
                (K, N+1, 3), then per drone u8 (1 when a flown plan follows) and its plan
                record, then with the braking per drone u8 (1 when an envelope follows) and
                the envelope: delay, horizontal and vertical deceleration, jerk, spread f64,
                then with the margins (M) f64 [m]

    plan record: drone u16, round u32, horizon L u16, t0 f64, dt f64, candidate u8
                 (full/short/tail), certified u8, iterations u16, primal f64, dual f64,
                 positions (L+1, 3), velocities (L+1, 3), accelerations (L, 3)

The decoders raise `planner.exceptions.WireError` for anything else (planner/protocol/
wire_frame.py says what).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from planner.config import BrakingEnvelope, PlannerConfig
from planner.exceptions import ConfigurationError, WireError
from planner.protocol.plan import Obstacle, Plan, ReplanRequest
from planner.protocol.wire_frame import (
    HEADER,
    KIND_NAMES,
    NOBODY,
    PLAN,
    REQUEST,
    STATION,
    Reader,
    Writer,
    decode_header,
    header,
)
from planner.world import World

Array = npt.NDArray[np.float64]

CANDIDATES = ("full", "short", "tail")
INDEPENDENT, HAS_ITERATION_BUDGET, HAS_TOPOLOGY, HAS_BRAKING, HAS_MARGINS = 1, 2, 4, 8, 16
"""The request's flags."""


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


def _settings(cfg: PlannerConfig) -> dict[str, object]:
    """The planner settings as JSON: every field, the world as `World.to_dict` says."""
    out: dict[str, object] = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)
                              if f.name != "world"}
    out["world"] = cfg.world.to_dict()
    return out


def _write_plan(w: Writer, plan: Plan) -> None:
    n = plan.horizon
    w.pack("HIHddBBHdd", plan.drone, plan.round_id, n, plan.t0, plan.dt,
           CANDIDATES.index(plan.candidate), int(plan.certified), plan.iterations,
           plan.primal_residual, plan.dual_residual)
    w.array(plan.positions, (n + 1, 3))
    w.array(plan.velocities, (n + 1, 3))
    w.array(plan.accelerations, (n, 3))


def _read_plan(r: Reader) -> Plan:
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


def encode_plan(report: PlanReport, fleet: str) -> bytes:
    """The bytes of an agent's plan for the station."""
    plan = report.plan
    w = Writer()
    _write_plan(w, plan)
    w.pack("Id", report.missing, report.iterating)
    return header(PLAN, fleet, plan.round_id, plan.iterations, plan.drone, STATION,
                   plan.horizon) + w.bytes()


def encode_request(envelope: RequestEnvelope, fleet: str) -> bytes:
    """The bytes of the station's replan request."""
    req, cfg = envelope.request, envelope.config
    m, n = req.size, cfg.horizon
    settings = json.dumps(_settings(cfg), separators=(",", ":")).encode("utf-8")
    topology = req.components is not None and req.diameters is not None
    flags = (INDEPENDENT * req.independent | HAS_ITERATION_BUDGET * (req.iteration_budget is
             not None) | HAS_TOPOLOGY * topology | HAS_BRAKING * (req.braking is not None)
             | HAS_MARGINS * (req.margins is not None))
    w = Writer()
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
    if req.margins is not None:
        w.array(req.margins, (m,))
    return header(REQUEST, fleet, req.round_id, 0, STATION, NOBODY, n) + w.bytes()


def decode_plan(data: bytes, fleet: str) -> PlanReport:
    """An agent's plan for the station."""
    h = decode_header(data, fleet)
    if h.kind != PLAN:
        raise WireError("kind", f"a {KIND_NAMES[h.kind]} where a plan was expected")
    r = Reader(data, HEADER.size)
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
    r = Reader(data, HEADER.size)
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
    if n != h.horizon or budget < 0 or iteration_budget < 0 or flags >= 2 * HAS_MARGINS:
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
    margins = None
    if flags & HAS_MARGINS:
        margins = r.array((m,))
        if (margins < 0).any():
            raise WireError("malformed", f"a negative margin: {margins.min()} m")
    r.done()
    request = ReplanRequest(
        h.round_id, t0, positions, velocities, references, adjacency, active, obstacles,
        tuple(flown), bool(flags & INDEPENDENT),
        iteration_budget if flags & HAS_ITERATION_BUDGET else None, components, diameters,
        braking, margins,
    )
    return RequestEnvelope(request, config, budget)


def _read_envelope(r: Reader, drone: int) -> BrakingEnvelope | None:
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
