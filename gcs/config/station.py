"""The ground station's settings (a fleet file's [station] table, gcs.config.fleet): each field
is a key, its type and bounds what the key may hold (read by planner.scenarios.reader)."""

from __future__ import annotations

import typing
from dataclasses import dataclass
from typing import Annotated, Literal

from annotated_types import Ge, Gt, Interval, Predicate

from planner.config import Expect

Above0 = Annotated[float, Gt(0)]
AtLeast0 = Annotated[float, Ge(0)]
Endpoint = Annotated[
    str,
    Predicate(lambda s: not s or "/" in s),
    Expect('a zenoh endpoint such as "tcp/127.0.0.1:7447"'),
]
Planners = Literal["inprocess", "processes", "zenoh"]
"""Where the planner agents run (`StationConfig.planners`)."""
GpsCorrections = Literal["off", "altitude", "position"]
"""What `StationConfig.gps_correction` may say (gcs.estimation.gps_correction)."""
Streamers = Literal["process", "inprocess"]
"""Where the setpoint streams run (`StationConfig.streamer`)."""
Executions = Literal["central", "onboard"]
"""Where each vehicle is flown from (`StationConfig.execution`)."""
StationLosses = Literal["continue", "hold"]
"""What onboard companions do when the station goes (`StationConfig.on_station_loss`)."""
PLANNERS = typing.get_args(Planners)
GPS_CORRECTIONS = typing.get_args(GpsCorrections)
STREAMERS = typing.get_args(Streamers)


@dataclass(frozen=True)
class StationConfig:
    """Ground-station settings (FLEET.toml `[station]`; `swarm-gcs sim` uses the defaults).

    Attributes:
        setpoint_rate: Attitude setpoints per vehicle per second [Hz].
        kp: Position feedback gain [1/s^2].
        kd: Velocity feedback gain [1/s].
        max_acc: Per-axis clip of the commanded acceleration [m/s^2].
        max_tilt: Largest roll or pitch sent [deg].
        estimate_hover_thrust: Refine each vehicle's hover thrust online.
        lost_timeout: Time without telemetry after which a vehicle is lost [s].
        lost_coast: A lost vehicle is also planned around as coasting at its last velocity for
            this long [s] (besides its last known position).
        connect_timeout: Time to wait for each vehicle's first heartbeat [s].
        ready_timeout: Time to wait after it for each vehicle's position estimate [s].
        deadline_fraction: A replan must be done within this fraction of replan_period.
        takeoff_altitude: Default start height above a landed vehicle's origin [m].
        land_at_end: Land at the end of the flight (else hold).
        zenoh: Listen for goal changes on zenoh (serve only).
        zenoh_listen: Zenoh endpoint the daemon listens on, e.g. "tcp/127.0.0.1:7447"
            ("" = zenoh's defaults).
        shared_mavsdk: One MAVSDK instance for every vehicle (cheaper, see
            gcs.vehicles.mavsdk_hub.MavsdkHub) rather than one per vehicle.
        planner_process: Run the planner in a worker process (its own GIL and core, see
            gcs.planning.planner_process) rather than a thread of the station's process.
        tracking_margin: Distance [m] the planner keeps (and certifies) on top of
            min_separation, for the vehicles' tracking error (both vehicles of a pair). 0.1 m:
            in the simulator's 24-drone sphere swap the truth came 0.01-0.03 m inside the
            planned separation in five runs and 0.072 m in one (a hard acceleration reversal
            at the closest approach), which 0.05 m let through to 0.38 m of 0.4.
        planners: Where the agents run: "inprocess" (one FleetPlanner, in a worker process as
            `planner_process` says), "processes" (one `swarm-gcs agent` process per drone on
            loopback, started and stopped by the station) or "zenoh" (external agents over
            zenoh: the station waits for their liveliness tokens, gcs/planning/zenoh_planner.py).
        planners_zenoh: Path of the zenoh JSON5 config of the station's planner session
            ("" = a router listening on `planners_listen`, multicast scouting off).
        planners_listen: Endpoint of that router, e.g. "tcp/0.0.0.0:7448".
        position_uncertainty: A vehicle's position error [m] (1 sigma, 3-D) when its autopilot
            reports no estimate accuracy; the planner's separation grows by the estimation
            margin (see gcs.estimation.margin).
        stall_timeout: Time [s] without a fresh setpoint from the station's loop after which
            the loop watchdog stops the offboard streams (0: no watchdog;
            gcs.streaming.loop_watchdog).
        estimate_acceleration_bias: Offset-free tracking: observe each vehicle's constant
            disturbance (a hover thrust or attitude estimate a little off, a steady push) from
            its velocities and take it off its commands (gcs.tracking.disturbance); reset on
            every mode change. Off by default: in sphere24's crossings it put more setpoints
            beyond the tracking margin (docs/tracking.md); the SITL fleet files turn it on.
        gps_correction: With an `origin`, hold each vehicle's estimated "altitude" or
            "position" (all axes) to its raw GPS fix on average, or "off"
            (gcs.estimation.gps_correction: EKF drift in PX4 SITL).
        velocity_from_positions: Correct each vehicle's reported velocity by its slow
            disagreement with the rate of its positions (gcs.estimation.velocity_bias).
        streamer: Where the setpoint streams run: "process" (a process of its own owning the
            vehicle links, gcs.streaming.process) or "inprocess" (the station's loop).
        resume_after_failsafe: Put a vehicle whose failsafe the station caused (its link or
            the station was out) back in offboard, replanned from where it is, once the link
            is back (gcs.station.recovery); a pilot's takeover is never overridden.
        zenoh_connect: A zenoh endpoint to connect to (a router, `swarm-gcs router`), with
            onboard execution; "" none.
        zenoh_config: With onboard execution, the station's zenoh JSON5 file (e.g. its
            credentials on a router with access control); "" none.
        execution: "central" (this station links to every vehicle and streams its setpoints)
            or "onboard" (each drone's companion computer flies it, `swarm-gcs onboard`, and
            the station supervises over zenoh: gcs.onboard).
        on_station_loss: With onboard execution, what the companions do when the station goes
            silent: "continue" their missions or "hold" where they are.
        tracking_lead: [s] The plans' accelerations are commanded this much early, the
            vehicles' response lag (`gcs.streaming.setpoints.FeedbackGains.lead`; the
            simulator's attitude lag is 0.06 s).
        response_lag: [s] The vehicles' response lag L, taken out of the feedback loop: the
            feedback is on each vehicle's state predicted to L from now (from its commands
            sent in the last L, gcs.tracking.prediction) against its plan then, instead of
            `tracking_lead`; the disturbance observer's lag too. 0: off (PX4 SIH: 0.2).
        response_lag_vertical: [s] The same for the vertical axis, the thrust's (PX4 SIH:
            0.04; 0 with `response_lag` > 0: predicted over the telemetry's age only).
        observe_positions: With `estimate_acceleration_bias`, the observer learns from the
            positions alone and its velocity estimate is the one fed back: the reported
            velocity is not used (PX4 SIH's EKF velocity is 0.2-0.4 m/s rms off the truth).
        widen_tracking_margin: Widen the margin of a vehicle that tracks its plans worse than
            its share of `tracking_margin`, from its measured tracking, for the next rounds
            (gcs.tracking.margins; logged), rather than fly it uncertified.
    """

    setpoint_rate: Annotated[float, Interval(gt=2, le=500)] = 50.0
    kp: Above0 = 4.0  # zero gains fly the plan open loop: any error grows without bound
    kd: Above0 = 3.5
    max_acc: Above0 = 4.0
    max_tilt: Annotated[float, Interval(gt=0, le=80)] = 35.0
    estimate_hover_thrust: bool = False
    lost_timeout: Above0 = 1.5
    lost_coast: AtLeast0 = 1.0
    connect_timeout: Above0 = 15.0
    ready_timeout: Above0 = 90.0
    deadline_fraction: Annotated[float, Interval(gt=0, le=1)] = 0.8
    takeoff_altitude: Above0 = 2.0
    land_at_end: bool = False
    zenoh: bool = True
    zenoh_listen: Endpoint = ""
    zenoh_connect: Endpoint = ""
    zenoh_config: Annotated[str, Expect("the path of a zenoh JSON5 file")] = ""
    shared_mavsdk: bool = True
    planner_process: bool = True
    tracking_margin: AtLeast0 = 0.1
    planners: Planners = "inprocess"
    planners_zenoh: Annotated[str, Expect("the path of a zenoh JSON5 file")] = ""
    planners_listen: Endpoint = "tcp/127.0.0.1:7448"
    position_uncertainty: AtLeast0 = 0.0
    stall_timeout: AtLeast0 = 0.5
    estimate_acceleration_bias: bool = False
    gps_correction: GpsCorrections = "off"
    velocity_from_positions: bool = True
    streamer: Streamers = "process"
    resume_after_failsafe: bool = True
    execution: Executions = "central"
    on_station_loss: StationLosses = "continue"
    tracking_lead: Annotated[float, Interval(ge=0, le=0.5)] = 0.06
    response_lag: Annotated[float, Interval(ge=0, le=0.5)] = 0.0
    response_lag_vertical: Annotated[float, Interval(ge=0, le=0.5)] = 0.0
    observe_positions: bool = False
    widen_tracking_margin: bool = True
