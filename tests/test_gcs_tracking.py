"""The tracking layer (gcs.tracking): offset-free tracking by the disturbance observer.

The plant is a point mass whose acceleration follows the command with a first-order lag
(the attitude loop), pushed by a constant disturbance, stepped at 500 Hz under 50 Hz
setpoints: the station's law (`compute_setpoint`) flies it as the streamer flies a vehicle,
the observer fed as the streamer feeds it (the velocity before, what was sent after).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from station_fakes import ScriptedPlanner, fake_station, line_scenario, wait_until
from virtual_time import VirtualClock, run_virtual

from gcs.streaming.host import LocalStreams
from gcs.streaming.setpoints import FeedbackGains, compute_setpoint
from gcs.tracking.disturbance import DisturbanceObserver, ObserverSettings
from gcs.tracking.margins import MarginMonitor, MarginSettings
from planner.protocol.plan import Plan

RATE, SUBSTEPS = 50.0, 10
"""Setpoints per second [Hz], plant steps per setpoint."""
HOVER = 0.5


def hold_plan(goal: np.ndarray, duration: float = 30.0, dt: float = 0.1) -> Plan:
    """At rest at `goal` [m] for `duration` [s]."""
    n = int(duration / dt)
    return Plan(0, 0, 0.0, dt, np.repeat(goal[None], n + 1, 0), np.zeros((n + 1, 3)),
                np.zeros((n, 3)))  # fmt: skip


def fly(
    plan: Plan,
    seconds: float,
    observer: DisturbanceObserver | None,
    push: tuple[float, float, float] = (0.0, 0.0, 0.0),
    lag: float = 0.06,
    flying: float = 0.0,
    gains: FeedbackGains | None = None,
    told_produced: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Times (K,) [s] and tracking errors (K, 3) [m] of the plant flying `plan` under a push
    [m/s^2]; the observer is told the vehicle flies from `flying` [s] on."""
    gains = gains or FeedbackGains()
    p, v, a = plan.sample(0.0)[0].copy(), np.zeros(3), np.zeros(3)
    d = np.asarray(push, float)
    dt = 1.0 / (RATE * SUBSTEPS)
    times, errors = [], []
    for k in range(int(seconds * RATE)):
        t = k / RATE
        estimate = None
        if observer is not None:
            estimate = observer.observe(t, v, flying=t >= flying)
        sp = compute_setpoint(plan, t, p, v, HOVER, gains, disturbance=estimate)
        produced = sp.produces(HOVER)  # after the tilt clip: what the vehicle is asked for
        if observer is not None and observer.active:
            observer.command(t, produced if told_produced else sp.acceleration)
        times.append(t)
        errors.append(plan.sample(t)[0] - p)
        for _ in range(SUBSTEPS):  # the vehicle: its acceleration lags the command
            a = a + (produced - a) * (dt / lag)
            v = v + (a + d) * dt
            p = p + v * dt
    return np.array(times), np.array(errors)


GOAL = np.array([1.0, 2.0, 3.0])
PUSH = (0.4, -0.3, -0.98)
"""[m/s^2] a hover thrust 10 % short (0.1 g down) and a steady sideways push."""


def test_a_constant_disturbance_is_removed_and_without_the_observer_it_stays() -> None:
    t, e = fly(hold_plan(GOAL), 12.0, DisturbanceObserver(ObserverSettings()), PUSH)
    assert np.linalg.norm(e[t >= 8.0], axis=1).max() < 0.002
    # the law without it holds the offset d / Kp (0.27 m here)
    t, e = fly(hold_plan(GOAL), 12.0, None, PUSH)
    assert np.allclose(e[-1], -np.array(PUSH) / FeedbackGains().kp, atol=0.005)


def test_a_wrong_lag_still_learns_the_disturbance_at_rest() -> None:
    """The observer's lag is 0.06 s; a vehicle that lags 0.15 s (ArduCopter's attitude
    input shaping) still settles on its plan."""
    observer = DisturbanceObserver(ObserverSettings())
    t, e = fly(hold_plan(GOAL), 12.0, observer, PUSH, lag=0.15)
    assert np.linalg.norm(e[t >= 8.0], axis=1).max() < 0.002
    assert np.allclose(observer.value, PUSH, atol=0.01)


def test_the_estimate_resets_on_a_mode_change_and_relearns() -> None:
    observer = DisturbanceObserver(ObserverSettings())
    fly(hold_plan(GOAL), 8.0, observer, PUSH)
    assert np.allclose(observer.value, PUSH, atol=0.01) and observer.active
    observer.observe(8.0, np.zeros(3), flying=False)  # HOLD, LAND, a pilot's mode
    assert not observer.active and not observer.value.any()
    # off offboard it learns nothing (the vehicle is not flying these commands)
    observer.observe(8.02, np.ones(3), flying=False)
    assert not observer.value.any()
    t, e = fly(hold_plan(GOAL), 14.0, observer, PUSH, flying=9.0)
    assert np.allclose(observer.value, PUSH, atol=0.01)


def test_a_saturated_command_does_not_wind_the_estimate_up() -> None:
    """A push larger than the tilt can hold (1.5 m/s^2 sideways against max_tilt 5 deg,
    0.86 m/s^2): the command stays clipped and the vehicle is blown away, but the observer is
    told what the attitude sent produces, so its estimate is the push; told the command
    before the tilt clip it would take the clipped excess for disturbance too, up to its
    bound."""
    gains = FeedbackGains(max_tilt=math.radians(5.0))
    observer = DisturbanceObserver(ObserverSettings())
    fly(hold_plan(GOAL), 6.0, observer, (0.0, 1.5, 0.0), gains=gains)
    assert abs(observer.value[1] - 1.5) < 0.02, observer.value
    wound = DisturbanceObserver(ObserverSettings())
    fly(hold_plan(GOAL), 6.0, wound, (0.0, 1.5, 0.0), gains=gains, told_produced=False)
    assert wound.value[1] == ObserverSettings().limit[0]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-50.0, 50.0)] * 3), min_size=1, max_size=60))
def test_the_estimate_stays_within_its_limits(velocities: list[tuple[float, ...]]) -> None:
    """Whatever the velocities (a glitching estimator), d_hat stays within its bounds."""
    s = ObserverSettings()
    observer = DisturbanceObserver(s)
    for k, v in enumerate(velocities):
        observer.observe(0.02 * k, np.array(v), flying=True)
        observer.command(0.02 * k, np.zeros(3))
    h, z = s.limit
    assert np.all(np.abs(observer.value[:2]) <= h) and abs(observer.value[2]) <= z
    assert np.all(np.isfinite(observer.value))


def station_pushed(observer: bool) -> tuple[list[float], list[float], list[bool]]:
    """A station (the streamer in its loop, virtual time) flying two fake vehicles, vehicle 0
    pushed 0.5 m/s^2 north-east: each one's largest tracking error over the last second, its
    estimate's horizontal size at the end of the flight, and whether it still observed after
    the station's end of flight (its vehicle in HOLD)."""
    scenario = line_scenario(2, duration=6.0)
    out: tuple[list[float], list[float], list[bool]] = ([], [], [])

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, ScriptedPlanner(scenario.planner),
                                  estimate_acceleration_bias=observer)  # fmt: skip
        fakes[0].push = np.array([0.5, 0.5, 0.0])
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 6.0)
            assert isinstance(gcs.streams, LocalStreams)
            observers = gcs.streams.streamer.observers
            for i in range(2):
                out[0].append(max(gcs.log.tracking_errors[i][-50:]))
                d = np.zeros(3) if observers is None else observers[i].value
                out[1].append(float(np.hypot(d[0], d[1])))
            await gcs.finish()
            await wait_until(gcs, 6.2)  # a tick or more with the vehicles in HOLD
            out[2].extend(o.active for o in observers or ())

    run_virtual(main)
    return out


def test_the_station_removes_a_push_and_resets_when_the_vehicle_leaves_offboard() -> None:
    """The plans restart at the vehicle every round (0.5 s): without the observer the push
    opens a few centimetres each round; with it the vehicle flies on its plans, the push
    found on vehicle 0 (0.71 m/s^2) and none on vehicle 1; at the end of the flight (HOLD)
    both estimates are reset."""
    errors, found, active = station_pushed(observer=True)
    assert errors[0] < 0.005 and errors[1] < 0.005, errors
    assert abs(found[0] - 0.5 * math.sqrt(2)) < 0.02 and found[1] < 0.01, found
    assert active == [False, False]
    errors, _, _ = station_pushed(observer=False)
    assert errors[0] > 0.02 and errors[1] < 0.005, errors


def test_a_vehicle_beyond_its_share_of_the_margin_is_widened_and_relaxed_later() -> None:
    """Tracking margin 0.1 m (0.05 m each): a sag every vehicle shares widens none; vehicle 1
    0.3 m off beyond it gets 0.31 m (0.3 * 1.2 - 0.05, rounded up to 0.01 m) for the next
    `rounds` periods, then none once it tracks again; a vehicle beyond the limit is held at
    the limit."""
    monitor = MarginMonitor(3, MarginSettings(tracking_margin=0.1, rounds=2))
    offsets: list[list[tuple[float, float, float]]] = [[], [], []]
    times: list[list[float]] = [[], [], []]

    def period(k: int, **beside: float) -> Any:
        for i in range(3):  # two setpoints each, 0.1 s apart, 5 ms from one vehicle to the next
            for t in (0.5 * k, 0.5 * k + 0.1):
                times[i].append(t + 0.005 * i)
                # all sag, deeper and deeper; some are also off to the side
                offsets[i].append((beside.get(f"v{i}", 0.0), 0.0, 0.1 + 0.4 * t))
        return monitor.margins(times, offsets, k)

    assert period(0) is None  # they sag together: as far apart as planned
    margins = period(1, v1=0.3)
    assert margins is not None and np.allclose(margins, [0.0, 0.31, 0.0]), margins
    margins = period(2, v2=2.0)  # the 0.3 m is still within the last 2 periods
    assert margins is not None and np.allclose(margins, [0.0, 0.31, 0.5]), margins
    margins = period(3)
    assert margins is not None and np.allclose(margins, [0.0, 0.0, 0.5]), margins
    assert period(4) is None
    assert monitor.widened == 2 and monitor.widest == 0.5


def test_the_streams_fly_the_vehicle_s_own_hover_thrust_where_it_reports_one() -> None:
    """Vehicle 1 reports its own hover thrust (as ArduCopter's MOT_THST_HOVER, read by its
    adapter into Telemetry.hover_thrust): its setpoints are made with it from then on; vehicle
    0, which reports none, keeps the fleet file's (the fakes' 0.5)."""
    scenario = line_scenario(2, duration=2.0)
    seen: list[list[float]] = []

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, ScriptedPlanner(scenario.planner))
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 0.5)
            seen.append(gcs.streams.hover_thrusts())
            gcs.links[1].telemetry.hover_thrust = 0.42
            await wait_until(gcs, 1.0)
            seen.append(gcs.streams.hover_thrusts())
            await gcs.finish()

    run_virtual(main)
    assert seen[0] == [0.5, 0.5]
    assert seen[1] == [0.5, pytest.approx(0.42)]
