"""The PX4-like firmware of one vehicle: flight modes, arming, the offboard failsafe, auto modes.

The state machine apart from MAVLink framing and from physics (Crazyswarm2's firmware over a
pluggable backend): :class:`Firmware` decides what the vehicle flies each physics step and
commands :class:`sim.physics.Quadrotor` through :class:`sim.autopilot.control.PositionController`.
The protocol layers on top (:mod:`sim.mavlink.commands`, :mod:`sim.mavlink.offboard`) call its
``request_*`` methods, which refuse with :class:`sim.autopilot.rejections.CommandRejected` carrying
the MAV_RESULT PX4 would answer.

Time: ``time`` is simulated seconds since the fleet started; :meth:`Firmware.step` advances it
by one physics step, and the fleet may jump it forward after a stalled loop.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from sim.autopilot.braking import HoldLimits, HoldTrajectory
from sim.autopilot.control import PositionController
from sim.autopilot.modes import Mode
from sim.autopilot.rejections import CommandRejected
from sim.link import mavlink as M
from sim.params import VehicleParams
from sim.physics import AttitudeCommand, Quadrotor

logger = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]

REST_SPEED = 0.02
"""[m/s] HOLD's braking trajectory is done once its reference is this slow and at its target."""
TAKEOFF_DONE_TOLERANCE = 0.15
"""TAKEOFF switches to HOLD within this distance [m] of the takeoff altitude."""
LAND_DISARM_DELAY = 1.0
"""LAND disarms after this many seconds on the ground."""
LAND_SPEED = 0.7
"""Descent speed of LAND in [m/s]."""
CONTROL_RATE_HZ = 50.0
"""Rate of the internal position controller in [Hz] (the attitude and thrust lags and the
integration run at the physics rate); it also runs at once after a mode or arming change."""
OFFBOARD_ENTRY_MAX_AGE = 0.5
"""OFFBOARD is entered only if the last setpoint is at most this old [s] (and within the
offboard timeout): PX4 wants a running stream before the switch."""
TAKEOFF_HEIGHTS = (0.5, 100.0)
"""Heights above home [m] a NAV_TAKEOFF with an explicit altitude may climb to."""


@dataclass(frozen=True)
class Setpoint:
    """The last valid offboard setpoint.

    Attributes:
        time: Simulated time it arrived, in [s].
        attitude: Attitude + thrust command (SET_ATTITUDE_TARGET), or None.
        position, velocity, acceleration: NED targets (SET_POSITION_TARGET_LOCAL_NED);
            None where ignored.
        yaw: Yaw target in [rad] for a position setpoint, None to keep the heading.
    """

    time: float
    attitude: AttitudeCommand | None = None
    position: Vec3 | None = None
    velocity: Vec3 | None = None
    acceleration: Vec3 | None = None
    yaw: float | None = None


class Firmware:
    """Modes, arming and the control schedule of one vehicle.

    Args:
        sysid: MAVLink system id, for the logs.
        params: Physical and protocol parameters.
        physics: The vehicle it flies.
        armed: Whether it starts armed (an airborne spawn).
        on_change: Called after every mode or arming change (the telemetry announces it).
    """

    def __init__(
        self,
        sysid: int,
        params: VehicleParams,
        physics: Quadrotor,
        armed: bool,
        on_change: Callable[[], None],
    ) -> None:
        self.sysid = sysid
        self.params = params
        self.physics = physics
        self.controller = PositionController(params.hover_thrust, params.max_tilt)
        self.on_change = on_change
        self.time = 0.0
        self.mode = Mode.HOLD
        self.armed = armed
        self.hold_position: Vec3 = (physics.x, physics.y, physics.z)
        self.hold_yaw = physics.yaw
        self.setpoint: Setpoint | None = None
        self._applied: Setpoint | None = None
        self._landed_since: float | None = None
        self._control_divider = max(1, round(params.physics_rate_hz / CONTROL_RATE_HZ))
        self._control_count = 0
        self._control_dirty = True
        self._takeoff_z = 0.0
        self.hold_trajectory: HoldTrajectory | None = None  # HOLD braking (PX4's Hold)
        self._trajectory_time = 0.0

    def hold_limits(self) -> HoldLimits:
        """HOLD's braking limits from the parameters (PX4's MPC_* names)."""
        p = self.params
        return HoldLimits(
            acc_hor=p.hold_acc_hor, jerk=p.hold_jerk, acc_up=p.hold_acc_up,
            acc_down=p.hold_acc_down,
        )  # fmt: skip
    def set_params(self, params: VehicleParams) -> None:
        """Take new parameters (PARAM_SET) in the physics and the controller too."""
        self.params = params
        self.physics.set_params(params)
        self.controller.configure(params.hover_thrust, params.max_tilt)

    # state changes -----------------------------------------------------------------------
    def set_mode(self, mode: Mode, reason: str) -> None:
        """Switch to ``mode`` and take the target it starts from (logged with ``reason``)."""
        if mode is self.mode:
            return
        logger.info("sysid %s: mode %s -> %s (%s)", self.sysid, self.mode.name, mode.name, reason)
        self.mode = mode
        self._applied = None
        self._control_dirty = True
        self.on_change()
        p = self.physics
        self.hold_trajectory = None
        if mode in (Mode.HOLD, Mode.POSCTL):
            if p.on_ground:
                self.hold_position = (p.x, p.y, 0.0)
            elif mode is Mode.HOLD:  # brakes as PX4's Hold does (sim.autopilot.braking)
                self.hold_trajectory = HoldTrajectory(
                    (p.x, p.y, p.z), (p.vx, p.vy, p.vz), (p.ax, p.ay, p.az), self.hold_limits()
                )
                self._trajectory_time = self.time
                self.hold_position = self.hold_trajectory.target
            else:
                self.hold_position = (p.x, p.y, p.z)
            self.hold_yaw = p.yaw
        elif mode is Mode.LAND:
            self.hold_position = (p.x, p.y, 0.0)
            self.hold_yaw = p.yaw
            self._landed_since = None
        elif mode is Mode.TAKEOFF:
            self.hold_position = (p.x, p.y, self._takeoff_z)
            self.hold_yaw = p.yaw

    def set_armed(self, armed: bool, reason: str) -> None:
        """Arm or disarm the motors (logged with ``reason``)."""
        if armed == self.armed:
            return
        logger.info("sysid %s: %s (%s)", self.sysid, "armed" if armed else "disarmed", reason)
        self.armed = armed
        self.physics.motors_on = armed
        self._control_dirty = True
        self.on_change()
        if armed and self.mode in (Mode.HOLD, Mode.POSCTL):
            p = self.physics
            self.hold_position = (p.x, p.y, p.z)
            self.hold_yaw = p.yaw
            self.hold_trajectory = None

    # requests (from commands) ------------------------------------------------------------
    def request_arm(self, arm: bool, force: bool) -> None:
        """Arm, or disarm (in flight only with ``force``), as PX4 allows."""
        if arm:
            if self.mode is Mode.LAND and not self.armed:
                raise CommandRejected(M.MAV_RESULT_DENIED, "arming denied in LAND")
        elif self.armed and not self.physics.on_ground and not force:
            raise CommandRejected(M.MAV_RESULT_DENIED, "disarm denied in flight")
        self.set_armed(arm, "command")

    def offboard_stream_ok(self) -> bool:
        """True if setpoints are streaming recently enough to enter OFFBOARD."""
        sp = self.setpoint
        limit = min(OFFBOARD_ENTRY_MAX_AGE, self.params.offboard_timeout)
        return sp is not None and self.time - sp.time <= limit

    def request_mode(self, mode: Mode) -> None:
        """Enter ``mode`` if PX4 would: OFFBOARD needs a stream, TAKEOFF needs the motors."""
        if mode is Mode.OFFBOARD and not self.offboard_stream_ok():
            raise CommandRejected(
                M.MAV_RESULT_TEMPORARILY_REJECTED, "offboard needs a running setpoint stream"
            )
        if mode is Mode.TAKEOFF:
            if not self.armed:
                raise CommandRejected(M.MAV_RESULT_TEMPORARILY_REJECTED, "takeoff while disarmed")
            self._takeoff_z = -self.params.takeoff_altitude
        self.set_mode(mode, "commanded")

    def request_takeoff(self, altitude_amsl: float) -> None:
        """Climb to ``altitude_amsl`` [m] (NaN: the MIS_TAKEOFF_ALT height) in TAKEOFF."""
        if not self.armed:
            raise CommandRejected(M.MAV_RESULT_TEMPORARILY_REJECTED, "takeoff while disarmed")
        height = self.params.takeoff_altitude
        if math.isfinite(altitude_amsl):
            height = altitude_amsl - self.params.home_alt_m
            low, high = TAKEOFF_HEIGHTS
            if height > high:
                raise CommandRejected(
                    M.MAV_RESULT_DENIED,
                    f"takeoff altitude {altitude_amsl} AMSL is {height:.1f} m up",
                )
            if height < low:  # PX4 climbs to MIS_TAKEOFF_ALT rather than refuse
                logger.info(
                    "sysid %s: takeoff altitude %.1f m above home is too low: using "
                    "MIS_TAKEOFF_ALT %.1f m",
                    self.sysid,
                    height,
                    self.params.takeoff_altitude,
                )
                height = self.params.takeoff_altitude
        self._takeoff_z = -height
        self.set_mode(Mode.TAKEOFF, "takeoff command")
        self.hold_position = (self.physics.x, self.physics.y, self._takeoff_z)

    def request_land(self) -> None:
        """Descend in LAND and disarm on the ground."""
        if not self.armed and self.physics.on_ground:
            raise CommandRejected(M.MAV_RESULT_DENIED, "already landed and disarmed")
        self.set_mode(Mode.LAND, "land command")

    # stepping ----------------------------------------------------------------------------
    def _control_due(self) -> bool:
        """True on the steps where the position controller runs (CONTROL_RATE_HZ)."""
        if self._control_dirty or self._control_count <= 0:
            self._control_dirty = False
            self._control_count = self._control_divider
            return True
        return False

    def step(self) -> None:
        """One fixed physics step: flight-mode logic, control, integration."""
        p = self.physics
        self.time += p.dt
        self._control_count -= 1
        if self.mode is Mode.OFFBOARD:
            self._offboard_step()
        if self.mode is not Mode.OFFBOARD:
            self._auto_step()
        p.step()

    def _offboard_step(self) -> None:
        p = self.physics
        sp = self.setpoint
        if sp is None or self.time - sp.time > self.params.offboard_timeout:
            age = math.inf if sp is None else self.time - sp.time
            action = Mode.LAND if self.params.offboard_loss_action == 4 else Mode.HOLD
            logger.warning(
                "sysid %s: offboard setpoints lost for %.2f s > %.2f s, failsafe %s",
                self.sysid,
                age,
                self.params.offboard_timeout,
                action.name,
            )
            self.set_mode(action, "offboard timeout")
        elif sp.attitude is not None:
            if sp is not self._applied:  # body-rate commands integrate in place
                p.set_command(sp.attitude)
                self._applied = sp
        elif self._control_due() or sp is not self._applied:
            self._applied = sp
            yaw = sp.yaw if sp.yaw is not None else self.hold_yaw
            p.set_command(
                self.controller.update(
                    (p.x, p.y, p.z),
                    (p.vx, p.vy, p.vz),
                    yaw,
                    target_position=sp.position,
                    target_velocity=sp.velocity or (0.0, 0.0, 0.0),
                    target_acceleration=sp.acceleration or (0.0, 0.0, 0.0),
                )
            )

    def _auto_step(self) -> None:
        p = self.physics
        mode = self.mode
        target = self.hold_position
        if mode is Mode.TAKEOFF and abs(p.z - self._takeoff_z) < TAKEOFF_DONE_TOLERANCE:
            self.set_mode(Mode.HOLD, "takeoff altitude reached")
            target = self.hold_position
        velocity_ff: Vec3 = (0.0, 0.0, 0.0)
        if mode is Mode.LAND:
            if p.on_ground:
                if self._landed_since is None:
                    self._landed_since = self.time
                elif self.armed and self.time - self._landed_since > LAND_DISARM_DELAY:
                    self.set_armed(False, "landed")
            target = (target[0], target[1], p.z)
            velocity_ff = (0.0, 0.0, LAND_SPEED)
        if not self._control_due():
            return
        if not self.armed:
            p.set_command(AttitudeCommand(0.0, 0.0, p.yaw, 0.0))
            return
        if p.on_ground and mode in (Mode.HOLD, Mode.POSCTL, Mode.LAND):
            # Armed on the ground and not asked to climb: idle.
            p.set_command(AttitudeCommand(0.0, 0.0, p.yaw, 0.1 * self.params.hover_thrust))
            self.hold_trajectory = None
            return
        trajectory = self.hold_trajectory if mode is Mode.HOLD else None
        if trajectory is not None:
            self._brake(trajectory)
            return
        p.set_command(
            self.controller.update(
                (p.x, p.y, p.z),
                (p.vx, p.vy, p.vz),
                self.hold_yaw,
                target_position=target,
                target_velocity=velocity_ff,
            )
        )

    def _brake(self, trajectory: HoldTrajectory) -> None:
        """HOLD's braking: track the jerk-limited reference to the stop point (feed-forward
        of its velocity and acceleration), stepped by the time since its last step."""
        p = self.physics
        dt = self.time - self._trajectory_time
        self._trajectory_time = self.time
        ref_p, ref_v, ref_a = trajectory.step(max(dt, 0.0))
        p.set_command(
            self.controller.update(
                (p.x, p.y, p.z), (p.vx, p.vy, p.vz), self.hold_yaw,
                target_position=ref_p, target_velocity=ref_v, target_acceleration=ref_a,
            )
        )  # fmt: skip
        target = trajectory.target
        if (
            max(abs(c) for c in ref_v) < REST_SPEED
            and max(abs(c) for c in ref_a) < REST_SPEED
            and max(abs(r - t) for r, t in zip(ref_p, target)) < 1e-3
        ):
            self.hold_trajectory = None  # there: hold the stop point as before

    def landed_state(self) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if self.physics.on_ground:
            return int(M.MAV_LANDED_STATE_ON_GROUND)
        if self.mode is Mode.TAKEOFF:
            return int(M.MAV_LANDED_STATE_TAKEOFF)
        if self.mode is Mode.LAND:
            return int(M.MAV_LANDED_STATE_LANDING)
        return int(M.MAV_LANDED_STATE_IN_AIR)
