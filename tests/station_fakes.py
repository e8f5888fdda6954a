"""Fakes for ground-station unit tests: virtual time, in-memory vehicles, a scripted planner.

- Time is virtual (`virtual_time.run_virtual`): nothing here may use threads (their results
  would race the clock's jumps).
- `FakeVehicle` is a `gcs.vehicles.session.VehicleSession` that flies the commanded acceleration
  exactly (attitude + thrust turned back into an acceleration with the configured hover thrust)
  and reports 50 Hz telemetry; `kill()` silences it, `failsafe(mode)` makes it leave offboard.
- `ScriptedPlanner` is a `gcs.planning.backends.Planner` that answers after a per-round delay (or
never),
  with straight-line plans tagged by round id, and keeps every request it was given.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine, Mapping
from typing import Any

import numpy as np
from virtual_time import VirtualClock

from flightmath.attitude import GRAVITY, Attitude, acceleration_from_attitude
from gcs.config.station import StationConfig
from gcs.config.vehicles import VehicleConfig
from gcs.estimation.frames import fleet_to_ned, vector_fleet_to_ned
from gcs.exceptions import VehicleCommandError
from gcs.station.ground_station import GroundStation
from gcs.vehicles.session import LinkState, Telemetry
from planner.config import PlannerConfig
from planner.protocol.plan import FleetPlan, Plan, ReplanRequest
from planner.scenarios.scenario import Scenario, parse_scenario

TELEMETRY_PERIOD = 0.02
"""[s] Telemetry (and integration) period of a fake vehicle."""
TAKEOFF_TIME = 3.0
"""[s] A landed fake vehicle's takeoff takes this long."""


# --- vehicles ------------------------------------------------------------------------------


class FakeVehicle:
    """An in-memory vehicle session that tracks the commanded acceleration exactly.

    Args:
        index: Its index in the fleet.
        vehicle: Its configuration (offset, hover thrust).
        clock: The station's clock [s].
        start: Where it hovers at first, fleet frame [m].
        refuse_offboard: `start_offboard` fails (the vehicle stays in its own mode).
        ignore_offboard: `start_offboard` is acknowledged but the vehicle stays in HOLD.
        velocity_bias: Added to the velocity it reports, NED [m/s] (PX4's EKF did this).
        offboard_timeout: [s] without a setpoint in OFFBOARD it switches to HOLD by itself (its
            offboard-loss failsafe); None: never.
    """

    def __init__(
        self,
        index: int,
        vehicle: VehicleConfig,
        clock: Callable[[], float],
        start: np.ndarray,
        refuse_offboard: bool = False,
        ignore_offboard: bool = False,
        on_ground: bool = False,
        velocity_bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
        offboard_timeout: float | None = None,
    ) -> None:
        self.index = index
        self.offboard_timeout = offboard_timeout
        self.last_setpoint = -float("inf")  # [s] clock time
        self.stopped = False  # released: no setpoint taken until resumed
        self.resumed = 0
        self.velocity_bias = np.array(velocity_bias, float)
        self.on_ground = on_ground
        self.vehicle = vehicle
        self.clock = clock
        self.telemetry = Telemetry()
        self.state = LinkState.IDLE
        self.braking = None  # its failsafe: the HOLD below (not modelled)
        self.loss_timeout = offboard_timeout
        self.position = fleet_to_ned(start, vehicle.offset)  # NED [m]
        self.velocity = np.zeros(3)  # NED [m/s]
        self.acceleration = np.zeros(3)  # NED [m/s^2], what the last setpoint commands
        self.push = np.zeros(3)  # NED [m/s^2], a disturbance added to it in offboard
        self.mode = "HOLD"
        self.refuse_offboard = refuse_offboard
        self.ignore_offboard = ignore_offboard
        self.silent = False  # sends no telemetry
        self.deaf = False  # receives no setpoint
        self.setpoints = 0
        self.released: list[str] = []
        self.commands: list[str] = []  # commands the station sent, in order
        self.states: list[LinkState] = []
        self._task: asyncio.Task[None] | None = None

    def set_state(self, state: LinkState, reason: str = "") -> None:
        if state is not self.state:
            self.state = state
            self.states.append(state)

    # --- what the tests do to it ---------------------------------------------------------

    def kill(self) -> None:
        """Stop all telemetry and hear nothing more (the vehicle, or its link, is gone)."""
        self.silent = self.deaf = True

    def revive(self) -> None:
        """Its link is back, both ways."""
        self.silent = self.deaf = False

    def failsafe(self, mode: str) -> None:
        """Leave offboard by itself for `mode` (e.g. "LAND"), as a PX4 failsafe would."""
        self.mode = mode

    # --- the session -----------------------------------------------------------------------

    async def connect(self) -> None:
        self.set_state(LinkState.CONNECTING)
        self._report()
        self._task = asyncio.create_task(self._run(), name=f"fake{self.index}")
        self.set_state(LinkState.CONNECTED)

    def _report(self) -> None:
        tel, now = self.telemetry, self.clock()
        tel.position_ned = self.position.copy()
        tel.velocity_ned = self.velocity + self.velocity_bias
        tel.position_time = tel.last_update = now
        tel.samples += 1
        tel.flight_mode = self.mode
        tel.armed = not self.on_ground
        tel.landed_state = "ON_GROUND" if self.on_ground else "IN_AIR"

    async def _run(self) -> None:
        while True:
            await asyncio.sleep(TELEMETRY_PERIOD)
            timeout = self.offboard_timeout
            if (
                timeout is not None and self.mode == "OFFBOARD"
                and self.clock() - self.last_setpoint > timeout
            ):
                self.mode = "HOLD"  # its offboard-loss failsafe: brakes as _run's HOLD does
            a = self.acceleration + self.push if self.mode == "OFFBOARD" else -self.velocity / 0.5
            dt = TELEMETRY_PERIOD
            self.position = self.position + self.velocity * dt + 0.5 * a * dt * dt
            self.velocity = self.velocity + a * dt
            if not self.silent:
                self._report()

    async def arm(self) -> None:
        self.commands.append("arm")

    async def takeoff(self, altitude: float) -> None:
        self.commands.append(f"takeoff {altitude:g}")
        if self.on_ground:
            self.set_state(LinkState.TAKING_OFF)
            self.mode = "TAKEOFF"
            await asyncio.sleep(TAKEOFF_TIME)
            self.on_ground = False
            self.mode = "HOLD"
        self.set_state(LinkState.CONNECTED)

    def send_attitude(self, roll: float, pitch: float, yaw: float, thrust: float) -> bool:
        if self.state not in (LinkState.CONNECTED, LinkState.STREAMING, LinkState.OFFBOARD):
            return False
        if self.stopped or self.deaf:
            return False  # released, or its link is down
        self.last_setpoint = self.clock()
        if self.state is LinkState.CONNECTED:
            self.set_state(LinkState.STREAMING)
        f = thrust / self.vehicle.hover_thrust * GRAVITY
        a = acceleration_from_attitude(Attitude(roll, pitch, yaw, f))  # fleet frame
        self.acceleration = vector_fleet_to_ned(a)
        self.setpoints += 1
        return True

    def keepalive(self, now: float) -> None:
        return None

    async def start_offboard(self) -> None:
        self.commands.append("offboard")
        if self.refuse_offboard:
            raise VehicleCommandError(self.index, "offboard start", "refused by the test")
        if not self.ignore_offboard:
            self.mode = "OFFBOARD"
        self.set_state(LinkState.OFFBOARD)

    def release(self, reason: str) -> None:
        self.released.append(reason)
        self.stopped = True

    async def resume(self) -> None:
        self.commands.append("resume")
        self.stopped = False
        self.resumed += 1
        self.set_state(LinkState.CONNECTED)

    def end(self) -> None:
        if self.state in (LinkState.CONNECTED, LinkState.STREAMING, LinkState.OFFBOARD):
            self.set_state(LinkState.ENDING)

    async def hold(self) -> None:
        if self.state in (LinkState.LOST, LinkState.STOPPED, LinkState.FAILSAFE):
            return
        self.commands.append("hold")
        self.mode = "HOLD"
        self.set_state(LinkState.HOLD)

    async def land(self) -> None:
        if self.state in (LinkState.LOST, LinkState.STOPPED, LinkState.FAILSAFE):
            return
        self.commands.append("land")
        self.mode = "LAND"
        self.set_state(LinkState.LANDING)

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            await asyncio.gather(self._task, return_exceptions=True)
            self._task = None
        self.set_state(LinkState.STOPPED)


class FakeVehicles:
    """A `SessionFactory` of `FakeVehicle`s starting at the scenario's starts."""

    def __init__(
        self,
        scenario: Scenario,
        refuse_offboard: tuple[int, ...] = (),
        ignore_offboard: tuple[int, ...] = (),
        on_ground: tuple[int, ...] = (),
        velocity_bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
        offboard_timeout: float | None = None,
        at: Mapping[int, Any] | None = None,
    ) -> None:
        self.scenario = scenario
        self.offboard_timeout = offboard_timeout
        self.at = dict(at or {})  # vehicles that are elsewhere than their start [m]
        self.on_ground = on_ground
        self.velocity_bias = velocity_bias
        self.refuse_offboard = refuse_offboard
        self.ignore_offboard = ignore_offboard
        self.made: list[FakeVehicle] = []
        self.closed = False

    def create(self, index: int, vehicle: VehicleConfig, clock: Callable[[], float]) -> FakeVehicle:
        start = np.asarray(self.at.get(index, self.scenario.drones[index].start), float)
        session = FakeVehicle(
            index,
            vehicle,
            clock,
            start,
            refuse_offboard=index in self.refuse_offboard,
            ignore_offboard=index in self.ignore_offboard,
            on_ground=index in self.on_ground,
            velocity_bias=self.velocity_bias,
            offboard_timeout=self.offboard_timeout,
        )
        self.made.append(session)
        return session

    def close(self) -> None:
        self.closed = True


# --- planner -------------------------------------------------------------------------------


def straight_plan(request: ReplanRequest, i: int, config: PlannerConfig) -> Plan:
    """Drone i from its state towards its reference at no more than 0.5 m/s, zero acceleration
    (tagged with the request's round id)."""
    n, dt = config.horizon, config.dt
    p0 = np.asarray(request.positions[i], float)
    step = np.asarray(request.references[i], float) - p0
    span = n * dt
    speed = float(np.linalg.norm(step)) / span
    v = step / span * (min(speed, 0.5) / speed if speed > 0 else 0.0)
    k = np.arange(n + 1)[:, None]
    return Plan(
        drone=i,
        round_id=request.round_id,
        t0=request.t0,
        dt=dt,
        positions=p0 + v * k * dt,
        velocities=np.repeat(v[None, :], n + 1, axis=0),
        accelerations=np.zeros((n, 3)),
    )


class ScriptedPlanner:
    """Answers each round after `delays[round_id]` [s] (default 0); never for `never` rounds.

    Rounds in `fallbacks` report every drone as flying a fallback; rounds in `failures` raise;
    rounds in `iterating` report that many seconds of their delay as iterations.
    """

    def __init__(
        self,
        config: PlannerConfig,
        delays: Mapping[int, float] | None = None,
        never: tuple[int, ...] = (),
        fallbacks: tuple[int, ...] = (),
        failures: tuple[int, ...] = (),
        iterating: Mapping[int, float] | None = None,
    ) -> None:
        self.config = config
        self.failures = failures
        self.iterating = dict(iterating or {})
        self.delays = dict(delays or {})
        self.never = never
        self.fallbacks = fallbacks
        self.requests: list[ReplanRequest] = []
        self.results: dict[int, FleetPlan] = {}
        self.closed = False

    async def start(self) -> None:
        return None

    async def plan(self, request: ReplanRequest) -> FleetPlan:
        self.requests.append(request)
        if request.round_id in self.never:
            await asyncio.get_running_loop().create_future()  # never set
        await asyncio.sleep(self.delays.get(request.round_id, 0.0))
        if request.round_id in self.failures:
            raise RuntimeError(f"round {request.round_id} fails on purpose")
        fallback = request.round_id in self.fallbacks
        plans = tuple(
            straight_plan(request, i, self.config) if request.is_active(i) else None
            for i in range(request.size)
        )
        result = FleetPlan(
            round_id=request.round_id,
            plans=plans,
            iterations=1,
            primal_residual=0.0,
            dual_residual=0.0,
            fallbacks=tuple(i for i, p in enumerate(plans) if p is not None) if fallback else (),
            wall_time=self.delays.get(request.round_id, 0.0),
            iteration_time=self.iterating.get(request.round_id),
        )
        self.results[request.round_id] = result
        return result

    async def close(self) -> None:
        self.closed = True


# --- a station on all of the above ------------------------------------------------------------


def line_scenario(size: int = 3, duration: float = 5.0, **planner: Any) -> Scenario:
    """`size` drones 1 m apart along y, each to fly 1 m north; replan every 0.5 s."""
    table = {"horizon": 20, "dt": 0.1, "replan_period": 0.5, "min_separation": 0.3, **planner}
    return parse_scenario(
        {
            "name": "line",
            "duration": duration,
            "planner": table,
            "drones": [
                {"start": [0.0, float(i), 1.0], "goal": [1.0, float(i), 1.0]} for i in range(size)
            ],
        }
    )


def fake_station(
    scenario: Scenario,
    clock: VirtualClock,
    planner: Any,
    refuse_offboard: tuple[int, ...] = (),
    ignore_offboard: tuple[int, ...] = (),
    on_ground: tuple[int, ...] = (),
    velocity_bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
    offboard_timeout: float | None = None,
    at: Mapping[int, Any] | None = None,
    **station: Any,
) -> tuple[GroundStation, list[FakeVehicle]]:
    """A station on fake vehicles (hover thrust 0.5, no offsets, every one reporting its
    velocity off by `velocity_bias`, NED [m/s], vehicle i at `at[i]` [m] rather than its start)
    and `planner`; the loop watchdog is off unless `stall_timeout` is given (virtual time has no
    stalls)."""
    vehicles = [VehicleConfig(url=f"fake://{i}", system_id=i + 1) for i in range(scenario.size)]
    factory = FakeVehicles(
        scenario, refuse_offboard, ignore_offboard, on_ground, velocity_bias, offboard_timeout, at
    )
    station.setdefault("stall_timeout", 0.0)
    gcs = GroundStation(
        scenario,
        vehicles,
        StationConfig(**station),
        planner=planner,
        clock=clock,
        sessions=factory,
    )
    return gcs, factory.made


def wait_until(gcs: GroundStation, t: float) -> Coroutine[Any, Any, None]:
    """Sleep until station time t [s]."""
    return asyncio.sleep(max(t - gcs.time(), 0.0))


def flown_round(gcs: GroundStation, i: int) -> int | None:
    """Round id of the plan vehicle i flies now (None: none)."""
    plan = gcs.fleet.plan_at(i, gcs.time())
    return None if plan is None else plan.round_id
