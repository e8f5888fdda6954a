"""Planner settings: the seed's design variables (N, T, delta, a_max, rho, Q, R) and ours.

These dataclasses are also the tables of the scenario and fleet files ([planner], [graph],
[network]): each field is a key, and what it may hold is its type, with annotated_types
bounds and, where the words of the error message cannot be derived from them, an `Expect`
(read by planner/scenarios/reader.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Annotated, Literal

import numpy as np
import numpy.typing as npt
from annotated_types import Ge, Gt, Interval

from planner.exceptions import ConfigurationError
from planner.world import World


@dataclass(frozen=True)
class Expect:
    """What a configuration key should hold, as its error message says it ("expected ...")."""

    text: str


Positive = Annotated[float, Gt(0), Expect("a number > 0")]
"""A finite number > 0 (a number that is not finite is told "a finite number")."""

GraphKind = Literal["complete", "none", "sequence", "range"]


@dataclass(frozen=True)
class PlannerConfig:
    """Settings of the MPC planner. Defaults are the seed's values.

    Attributes:
        horizon: N, prediction horizon in steps.
        dt: T, discretisation time step in [s].
        replan_period: Time between replans in [s] (the seed's MPC_period).
        min_separation: delta, minimum allowed distance between two drones in [m].
        max_acc: Per-axis acceleration bound in [m/s^2], ||a||_inf <= max_acc.
        rho: ADMM penalty (the seed's c / rho).
        max_iterations: Cap on ADMM iterations per replan (the seed runs exactly 45).
        q_position: Weight of the position error in Q.
        q_velocity: Weight of the velocity error in Q.
        r_acceleration: Weight of the acceleration in R.
        safety_margin: Extra distance in [m] the coordination step plans with on top of
            min_separation, so that the ADMM gap and the motion between samples stay above it.
        tolerance: ADMM stops when the primal and dual residuals are below this, in [m].
        model: "zoh" for the exact zero-order-hold discretisation, "euler" for the seed's.
        commands: "prediction" (the feasible u of the prediction step) or "coordination"
            (the seed's second difference of w).
        tilt: Angle in [rad] by which each pair's constraint normal is turned sideways, so that
            head-on encounters pass each other instead of deadlocking.
        corridor: Half-width [m] of the corridor around each drone's leg (from its last target,
            or its start, to its current target) that its plans keep to (0: none): a prism of
            eight sides, capped and chamfered at its ends (planner/admm/area_rows.py); its
            vertices are at most 1.17 half-widths from the leg.
        settle_radius: Within this distance [m] of its target by the next replan (its
            distance less its speed times replan_period, at the round's start) a drone
            plans that round with stiffer, critically damped weights (`settle_stiffness`
            times q_position, and the velocity weight that damps it critically;
            planner/admm/model.py `round_config`): the seed's weights leave a 4 % overshoot
            and a slow return (1 rad/s), which cost about 3 s of every arrival within a 5 cm
            tolerance. 0: the seed's weights throughout.
        settle_stiffness: The factor on q_position within `settle_radius` (>= 1; 16 doubles
            the natural frequency).
        world: The flight area: floor, ceiling, fence, speed limits and static obstacles
            (planner/world.py); a scenario's or fleet file's [world] table, not a [planner]
            key.
    """

    horizon: int = 30
    dt: float = 0.1
    replan_period: float = 1.0
    min_separation: float = 0.4
    max_acc: float = 1.0
    rho: float = 40.0
    max_iterations: int = 45
    q_position: float = 10.0
    q_velocity: float = 0.0
    r_acceleration: float = 13.0
    safety_margin: float = 0.03
    tolerance: float = 1e-3
    model: Literal["zoh", "euler"] = "zoh"
    commands: Literal["prediction", "coordination"] = "prediction"
    tilt: float = 0.25
    corridor: float = 1.5
    settle_radius: float = 0.5
    settle_stiffness: float = 16.0
    world: World = field(default=World(), metadata={"key": False})

    def __post_init__(self) -> None:
        checks = [
            (self.horizon >= 2, "horizon must be an integer >= 2"),
            (self.dt > 0, "dt must be > 0 [s]"),
            (self.replan_period > 0, "replan_period must be > 0 [s]"),
            (
                self.replan_period <= self.horizon * self.dt + 1e-9,
                "replan_period must not exceed horizon * dt (the plan would run out)",
            ),
            (self.min_separation >= 0, "min_separation must be >= 0 [m]"),
            (self.max_acc > 0, "max_acc must be > 0 [m/s^2]"),
            (self.rho > 0, "rho must be > 0"),
            (self.max_iterations >= 1, "max_iterations must be >= 1"),
            (self.q_position >= 0 and self.q_velocity >= 0, "Q weights must be >= 0"),
            (self.r_acceleration > 0, "r_acceleration must be > 0"),
            (self.safety_margin >= 0, "safety_margin must be >= 0 [m]"),
            (self.tolerance > 0, "tolerance must be > 0 [m]"),
            (self.corridor >= 0, "corridor must be >= 0 [m] (0: none)"),
            (self.settle_radius >= 0, "settle_radius must be >= 0 [m] (0: none)"),
            (self.settle_stiffness >= 1, "settle_stiffness must be >= 1"),
            (isinstance(self.world, World), "world must be a planner.world.World"),
            (self.model in ("zoh", "euler"), "model must be 'zoh' or 'euler'"),
            (
                self.commands in ("prediction", "coordination"),
                "commands must be 'prediction' or 'coordination'",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigurationError(message)

    @property
    def steps_per_replan(self) -> int:
        """Number of planning steps executed between two replans."""
        return max(1, int(round(self.replan_period / self.dt)))

    @property
    def planning_separation(self) -> float:
        """Separation in [m] the coordination step enforces: delta plus the safety margin."""
        return self.min_separation + self.safety_margin


@dataclass(frozen=True)
class GraphConfig:
    """The communication graph.

    Attributes:
        kind: "complete", "none", "sequence" (cycled adjacency matrices) or "range".
        sequence: For kind "sequence", the adjacency matrices, shape (G, M, M), 0/1, symmetric.
        update_every: For kind "sequence", replans per graph of the sequence.
        range: For kind "range", communication range in [m].
        max_neighbours: At most this many neighbours per drone, nearest first (0: no cap).
            A pair stays linked only if each drone is among the other's nearest
            `max_neighbours` of its graph neighbours, so every drone keeps at most that many;
            the pairs cut are planned as drones that do not talk (planner/safety/commitment.py).
    """

    kind: GraphKind = "complete"
    sequence: tuple[npt.NDArray[np.bool_], ...] = field(default_factory=tuple)
    update_every: Annotated[int, Ge(1), Expect("an integer >= 1 (replans per graph)")] = 1
    range: Positive = 3.0
    max_neighbours: Annotated[
        int, Ge(0), Expect("an integer >= 0 (neighbours per drone; 0: no cap)")
    ] = 0


@dataclass(frozen=True)
class NetworkConfig:
    """The radio links between the drones, as a scenario describes them (its [network] table).

    Attributes:
        loss: Probability in [0, 1] that a message between two agents is lost.
        seed: Seed of the random draws that decide which messages are lost.
    """

    loss: Annotated[float, Interval(ge=0, le=1)] = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0:  # also false for NaN
            raise ConfigurationError(f"loss must be a probability in [0, 1], got {self.loss!r}")


@dataclass(frozen=True)
class BrakingEnvelope:
    """What a vehicle's own failsafe does when its setpoints stop, as the certificate bounds it
    (planner/safety/braking.py holds the geometry and the proof; the measured envelopes per
    autopilot kind are in README's guarantee section).

    The model, from the instant of the last setpoint, with the vehicle at position p, velocity
    v and last commanded acceleration a (fleet frame, x north, y east, z up):

    1. For `delay` seconds it keeps the commanded acceleration a (PX4: COM_OF_LOSS_T, the
       attitude and thrust setpoint held until the offboard-loss failsafe fires).
    2. Then it brakes, horizontally along its horizontal velocity at that moment and
       vertically on its own: each a jerk-limited time-optimal stop (the acceleration changes
       by at most `jerk` per second, brakes by at most `horizontal_deceleration` and
       `vertical_deceleration`), the horizontal acceleration across the velocity taken to
       zero the same way; then it holds where it stopped (or flies back to the altitude it
       had at the switch, as PX4's Hold does: the bound covers both).
    3. Anywhere within `spread` of that motion (the measured scatter about the model, from
       the vehicle's actual state: wind, the autopilot's own law, velocity errors; the
       station's tracking margin covers plan against actual position). The certificate's bound
       also holds for any braking that reaches no further along each axis.

    Attributes:
        delay: [s] After the last setpoint, the time during which the vehicle keeps its last
            commanded acceleration before it brakes (>= 0).
        horizontal_deceleration: [m/s^2] Horizontal braking deceleration (> 0).
        vertical_deceleration: [m/s^2] Vertical braking deceleration, the smaller of up and
            down (> 0).
        jerk: [m/s^3] Jerk limit of the braking (> 0).
        spread: [m] Radius about the model's motion that covers the measured scatter (>= 0).
    """

    delay: float
    horizontal_deceleration: float
    vertical_deceleration: float
    jerk: float
    spread: float

    def __post_init__(self) -> None:
        checks = [
            (math.isfinite(self.delay) and self.delay >= 0, "delay must be >= 0 [s]"),
            (math.isfinite(self.horizontal_deceleration) and self.horizontal_deceleration > 0,
             "horizontal deceleration must be > 0 [m/s^2]"),
            (math.isfinite(self.vertical_deceleration) and self.vertical_deceleration > 0,
             "vertical deceleration must be > 0 [m/s^2]"),
            (math.isfinite(self.jerk) and self.jerk > 0, "jerk must be > 0 [m/s^3]"),
            (math.isfinite(self.spread) and self.spread >= 0, "spread must be >= 0 [m]"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigurationError(f"braking envelope: {message}, got {self!r}")


PX4_HOLD_DEFAULTS = BrakingEnvelope(delay=1.0, horizontal_deceleration=3.0,
                                    vertical_deceleration=3.0, jerk=4.0,
                                    spread=0.15)
"""PX4's documented defaults for its Hold braking (parameter reference): COM_OF_LOSS_T 1.0 s,
MPC_ACC_HOR 3 m/s^2, the smaller of MPC_ACC_UP_MAX 4 and MPC_ACC_DOWN_MAX 3 m/s^2,
MPC_JERK_AUTO 4 m/s^3; the spread a guess until measured on PX4 SITL."""

SIMULATOR_HOLD = BrakingEnvelope(delay=0.5, horizontal_deceleration=3.0,
                                 vertical_deceleration=3.0, jerk=4.0, spread=0.0)
"""Our simulator's HOLD, provisional until measured (sim/autopilot: offboard_timeout 0.5 s,
then PX4's Hold limits, which the simulator's HOLD is to follow: issue 23); no spread, as on
the ideal plant (`swarm-gcs plan`), whose vehicles brake exactly so. A spread adds to the
separation of every pair, stopped ones included: two vehicles at rest delta + 2 spread apart
are at their floor, and any plan that widens their envelopes then fails."""
