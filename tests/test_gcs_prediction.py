"""The state predicted over the vehicle's response lag (gcs.tracking.prediction) and the
disturbance observer on positions (gcs.tracking.disturbance, `from_positions`): a vehicle
whose reported velocity is wrong (PX4 SIH's EKF) flown on the positions' own velocity."""

from __future__ import annotations

from collections import deque

import numpy as np
from station_fakes import ScriptedPlanner, fake_station, line_scenario, wait_until
from test_gcs_tracking import hold_plan
from virtual_time import VirtualClock, run_virtual

from gcs.streaming.host import LocalStreams
from gcs.streaming.setpoints import FeedbackGains, compute_setpoint
from gcs.tracking.disturbance import DisturbanceObserver, ObserverSettings
from gcs.tracking.prediction import Predictor

RATE = 50.0
HOVER = 0.5


def test_the_prediction_carries_the_state_on_the_commands_sent_a_lag_earlier() -> None:
    predictor = Predictor(lag=0.2)
    for k in range(20):  # 0 until t = 0.2 s, then 1 m/s^2 north: acting from 0.4 s on
        predictor.command(0.02 * k, np.array([1.0 if k >= 10 else 0.0, 0.0, 0.0]))
    p, v = predictor.predict(np.zeros(3), np.array([0.0, 0.5, 0.0]), 0.3, 0.6, None)
    assert np.allclose(p, [0.5 * 0.2**2, 0.5 * 0.3, 0.0]) and np.allclose(v, [0.2, 0.5, 0.0])
    # with a disturbance estimate, accelerated by it too (from the first command on)
    p, v = predictor.predict(np.zeros(3), np.zeros(3), 0.3, 0.6, np.array([0.0, 0.0, -1.0]))
    assert np.allclose(v, [0.2, 0.0, -0.3]) and np.isclose(p[2], -0.5 * 0.3**2)
    predictor.reset()
    p, v = predictor.predict(np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.0, 0.2, None)
    assert np.allclose(p, [0.2, 0.0, 0.0]) and np.allclose(v, [1.0, 0.0, 0.0])


def test_each_axis_is_predicted_over_its_own_lag() -> None:
    """PX4's thrust acts 0.04 s late, its attitude 0.2 s: a climb and a sideways command
    sent at 0.2 s act from 0.24 s and 0.4 s on."""
    predictor = Predictor((0.2, 0.2, 0.04))
    assert predictor.lag == 0.2
    for k in range(20):
        predictor.command(0.02 * k, np.array([0.0, 1.0, 1.0]) if k >= 10 else np.zeros(3))
    _, v = predictor.predict(np.zeros(3), np.zeros(3), 0.2, 0.5, None)
    assert np.allclose(v, [0.0, 0.1, 0.26])


def fly(
    seconds: float,
    delay: float,
    predictor: Predictor | None = None,
    observer: DisturbanceObserver | None = None,
    push: tuple[float, float, float] = (0.0, 0.0, 0.0),
    wave: float = 0.0,
    velocity_error: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (K, 3) [m] and commands (K, 3) [m/s^2] of a vehicle that flies each command
    `delay` [s] late, holding the origin under `push` [m/s^2] (plus 0.3 m/s^2 north at
    `wave` rad/s), its reported velocity `velocity_error` [m/s] off."""
    plan, gains = hold_plan(np.zeros(3)), FeedbackGains()
    p, v, sent = np.zeros(3), np.zeros(3), deque[np.ndarray]()
    late, dt = int(round(delay * RATE)), 1.0 / RATE
    positions, commands = [], []
    for k in range(int(seconds * RATE)):
        t = k * dt
        reported, d = v + np.array(velocity_error), None
        if observer is not None and observer.settings.from_positions:
            d = observer.observe_position(t, p, reported, flying=True)
            reported = observer.velocity if observer.active else reported
        elif observer is not None:
            d = observer.observe(t, reported, flying=True)
        if predictor is None:
            sp = compute_setpoint(plan, t, p, reported, HOVER, gains, disturbance=d)
        else:
            p_then, v_then = predictor.predict(p, reported, t, t + predictor.lag, d)
            sp = compute_setpoint(plan, t + predictor.lag, p_then, v_then, HOVER, gains,
                                  disturbance=d)  # fmt: skip
        a = sp.produces(HOVER)
        for model in (predictor, observer):
            if model is not None:
                model.command(t, a)
        sent.append(a)
        acting = sent.popleft() if len(sent) > late else np.zeros(3)
        acting = acting + np.array(push) + np.array([0.3 * np.sin(wave * t), 0.0, 0.0])
        p, v = p + v * dt + 0.5 * acting * dt * dt, v + acting * dt
        positions.append(p.copy())
        commands.append(a)
    return np.array(positions), np.array(commands)


def test_with_the_lag_predicted_the_feedback_does_not_amplify_what_the_lag_delays() -> None:
    """A vehicle 0.2 s late (PX4 SIH's attitude loop): a push at 4 rad/s, where the lag takes
    most of the law's phase margin, moves it less and the commands half as much when the
    feedback is on the state predicted to when each setpoint acts (and at the lag the
    predictor is told, a 0.25 s vehicle likewise)."""
    plain_p, plain_a = fly(20.0, 0.2, wave=4.0)
    p, a = fly(20.0, 0.2, Predictor(0.2), wave=4.0)
    assert np.abs(p[250:, 0]).max() < 0.75 * np.abs(plain_p[250:, 0]).max()
    assert np.sqrt(np.mean(a[250:, 0] ** 2)) < 0.55 * np.sqrt(np.mean(plain_a[250:, 0] ** 2))
    p, _ = fly(20.0, 0.25, Predictor(0.2), wave=4.0)
    assert np.abs(p[250:, 0]).max() < 0.75 * np.abs(fly(20.0, 0.25, wave=4.0)[0][250:, 0]).max()


def test_a_wrong_reported_velocity_moves_the_vehicle_unless_observed_from_positions() -> None:
    """The reported velocity 0.4 m/s off (PX4 SIH's EKF, for seconds at a time) and a
    0.3 m/s^2 push: the observer on velocities takes the velocity's error for a place to
    fly to (0.43 m off); on positions it learns the push and the true velocity, and the
    vehicle holds its plan."""
    lag = 0.2
    observer = DisturbanceObserver(ObserverSettings(lag=lag))
    p, _ = fly(12.0, lag, Predictor(lag), observer, (0.3, 0.0, 0.0), velocity_error=(0.4, 0, 0))
    assert abs(p[-1, 0]) > 0.3
    observer = DisturbanceObserver(ObserverSettings(lag=lag, from_positions=True,
                                                    bandwidth=4.0, velocity_bandwidth=6.0))
    p, _ = fly(12.0, lag, Predictor(lag), observer, (0.3, 0.0, 0.0), velocity_error=(0.4, 0, 0))
    assert np.abs(p[300:]).max() < 0.002
    assert np.allclose(observer.value, [0.3, 0.0, 0.0], atol=0.01)
    assert np.allclose(observer.velocity, 0.0, atol=0.01)
    observer.observe_position(12.5, p[-1], np.zeros(3), flying=False)  # HOLD: reset
    assert not observer.active and not observer.value.any()


def test_the_station_flies_on_the_predicted_state_and_the_positions_velocity() -> None:
    """The station (the streamer in its loop, virtual time) with `response_lag` and
    `observe_positions`: vehicle 0, pushed 0.5 m/s^2 north-east, flies on its plans; the
    velocity the station publishes is the observer's."""
    scenario = line_scenario(2, duration=6.0)
    out: dict[str, object] = {}

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, ScriptedPlanner(scenario.planner),
                                  estimate_acceleration_bias=True, observe_positions=True,
                                  response_lag=0.06, response_lag_vertical=0.03)  # fmt: skip
        fakes[0].push = np.array([0.5, 0.5, 0.0])
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 6.0)
            assert isinstance(gcs.streams, LocalStreams)
            streamer = gcs.streams.streamer
            assert streamer.observers is not None and streamer.predictors is not None
            out["errors"] = [max(gcs.log.tracking_errors[i][-50:]) for i in range(2)]
            out["found"] = streamer.observers[0].value.copy()
            out["velocity"] = (gcs.streams.state_of(0)[1], streamer.observers[0].velocity)
            await gcs.finish()

    run_virtual(main)
    errors = out["errors"]
    assert isinstance(errors, list) and max(errors) < 0.01, errors
    assert np.allclose(out["found"], [0.5, 0.5, 0.0], atol=0.05), out["found"]
    published, observed = out["velocity"]  # type: ignore[misc]
    assert np.array_equal(published, observed)
