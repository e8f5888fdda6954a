"""Physical and protocol parameters of one simulated vehicle.

Frames: NED (x north, y east, z down) in the vehicle's local frame, as MAVLink reports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from sim.exceptions import ParamsError

OFFBOARD_LOSS_ACTIONS = {5: "Hold", 4: "Land"}
"""The COM_OBL_RC_ACT values the simulator flies (PX4's numbers)."""


@dataclass(frozen=True)
class VehicleParams:
    """Everything that shapes one vehicle's flight; the defaults fly clean (no wind, no noise).

    Attributes:
        mass: Vehicle mass in [kg].
        hover_thrust: Normalised thrust (0..1) that balances gravity; thrust t gives a force of
            ``t / hover_thrust * mass * g`` along body -z.
        attitude_tau: Time constant of the first-order attitude response in [s].
        thrust_tau: Time constant of the first-order thrust response in [s].
        max_tilt: Largest tilt (angle of body z from vertical) the vehicle flies, in [rad].
        drag: Linear drag coefficient in [N s/m], on the velocity relative to the air.
        thrust_gain: The force the motors give over the one ``hover_thrust`` predicts: 0.9
            makes the true hover thrust ``hover_thrust / 0.9`` (11 % more: a heavier payload,
            a sagging battery), unknown to the vehicle's own controllers and to the station.
        force_ned: A constant external force in NED [N] (a steady push: a tether, a wind
            force that does not depend on the speed), also unknown to both.
        wind_ned: Constant wind velocity in NED [m/s].
        gust_std: Standard deviation of the gust velocity per axis in [m/s] (first-order
            Gauss-Markov process of correlation time ``gust_tau``); 0 disables gusts.
        gust_tau: Correlation time of the gusts in [s].
        position_noise_std: Standard deviation of the reported position noise in [m].
        velocity_noise_std: Standard deviation of the reported velocity noise in [m/s].
        attitude_noise_std: Standard deviation of the reported attitude noise in [rad].
        offboard_timeout: Setpoint silence after which OFFBOARD falls back to its
            offboard-loss action, in [s] (PX4 COM_OF_LOSS_T).
        offboard_loss_action: What it does then (PX4 COM_OBL_RC_ACT): 5 Hold (braking as PX4
            does, `sim.autopilot.braking`) or 4 Land.
        hold_acc_hor: Horizontal deceleration of HOLD's braking [m/s^2] (PX4 MPC_ACC_HOR).
        hold_jerk: Jerk limit of HOLD's braking [m/s^3] (PX4 MPC_JERK_AUTO).
        hold_acc_up, hold_acc_down: Vertical acceleration limits of HOLD [m/s^2] (PX4
            MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX).
        takeoff_altitude: Altitude above the ground a NAV_TAKEOFF climbs to, in [m]
            (PX4 MIS_TAKEOFF_ALT).
        physics_rate_hz: Fixed integration rate in [Hz] (250 or more).
        home_lat_deg, home_lon_deg, home_alt_m: Geodetic position of the local NED origin
            (WGS84 degrees, AMSL metres), for GLOBAL_POSITION_INT and HOME_POSITION.
        seed: Seed of the gust and noise generators (vehicle i uses ``seed + i``);
            None draws a fresh seed.
    """

    mass: float = 1.0
    hover_thrust: float = 0.5
    attitude_tau: float = 0.06
    thrust_tau: float = 0.03
    max_tilt: float = 0.6
    drag: float = 0.05
    thrust_gain: float = 1.0
    force_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gust_std: float = 0.0
    gust_tau: float = 2.0
    position_noise_std: float = 0.0
    velocity_noise_std: float = 0.0
    attitude_noise_std: float = 0.0
    offboard_timeout: float = 0.5
    offboard_loss_action: int = 5
    hold_acc_hor: float = 3.0
    hold_jerk: float = 4.0
    hold_acc_up: float = 4.0
    hold_acc_down: float = 3.0
    takeoff_altitude: float = 2.5
    physics_rate_hz: float = 250.0
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 488.0
    seed: int | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float | int) and not isinstance(value, bool):
                if not math.isfinite(value):
                    raise ParamsError(f.name, value, "a finite number")
        positive = (
            "mass", "attitude_tau", "thrust_tau", "gust_tau", "offboard_timeout",
            "hold_acc_hor", "hold_jerk", "hold_acc_up", "hold_acc_down", "thrust_gain",
        )  # fmt: skip
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ParamsError(name, getattr(self, name), "> 0")
        if not 0.05 <= self.hover_thrust <= 0.95:
            raise ParamsError("hover_thrust", self.hover_thrust, "in [0.05, 0.95]")
        if not 0.05 <= self.max_tilt <= 1.4:
            raise ParamsError("max_tilt", self.max_tilt, "in [0.05, 1.4] rad")
        nonnegative = (
            "drag",
            "gust_std",
            "position_noise_std",
            "velocity_noise_std",
            "attitude_noise_std",
        )
        for name in nonnegative:
            if getattr(self, name) < 0.0:
                raise ParamsError(name, getattr(self, name), ">= 0")
        if self.offboard_loss_action not in OFFBOARD_LOSS_ACTIONS:
            raise ParamsError(
                "offboard_loss_action", self.offboard_loss_action,
                " or ".join(f"{k} ({v})" for k, v in OFFBOARD_LOSS_ACTIONS.items()),
            )
        if self.physics_rate_hz < 250.0:
            raise ParamsError("physics_rate_hz", self.physics_rate_hz, ">= 250 Hz")
        if not 0.5 <= self.takeoff_altitude <= 100.0:
            raise ParamsError("takeoff_altitude", self.takeoff_altitude, "in [0.5, 100] m")
        if len(self.wind_ned) != 3 or not all(math.isfinite(w) for w in self.wind_ned):
            raise ParamsError("wind_ned", self.wind_ned, "three finite numbers (NED, m/s)")
        if len(self.force_ned) != 3 or not all(math.isfinite(f) for f in self.force_ned):
            raise ParamsError("force_ned", self.force_ned, "three finite numbers (NED, N)")
