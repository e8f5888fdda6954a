"""`swarm-gcs serve` against real PX4 SITL (SIH physics), two instances shared by the module:
a SIGTERM during takeoff holds, one vehicle flies to a goal and holds, two vehicles swap places
4 m apart with the separation checked on SIH's ground truth, and (last: PX4 then flies RTL and
lands) a stall of the station's loop hands the vehicle to its own failsafe. Skipped where
../shared/px4-sitl is absent.

Real time throughout (PX4 SITL is lockstep-free): about 3 minutes on two cores.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sitl_serve
from px4_sitl import (
    GROUND_AMSL,
    ORIGIN,
    SKIP_REASON,
    Px4,
    Truth,
    available,
    mean_position,
    min_separation,
)
from sitl_serve import flight_end, messages, stall_in_flight, steady_state_errors

from gcs.ports import free_tcp_port

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

pytestmark = [
    pytest.mark.skipif(not available(), reason=SKIP_REASON),
    pytest.mark.timeout(300),
]

ROOT = Path(__file__).resolve().parents[1]
HOVER_THRUST = 0.49
"""SIH's quad, normalised (../shared/px4-sitl/README.md)."""
MIN_SEPARATION = 0.5
"""[m] the swap's min_separation, checked on the truth."""
GOAL_ERROR = 0.6
"""[m] on the truth, the mean position over the flight's last `SETTLED` seconds (the issue's
figure). Each PX4's EKF wanders 0.29 m rms off SIH's truth horizontally in flight; with
`gps_correction = "position"` the station's positions are 0.15 m rms off
(gcs.estimation.gps_correction) and the swap ends 0.07-0.41 m from the goals (0.11-0.63 m without
it)."""
TRUTH_SETTLED = 0.3
"""[m] one vehicle's truth at its goal (the issue's figure): 0.15 m in the test, 0.05-0.22 m
over 25-s flights with `PX4_TRACKING`."""
SETTLED = 6.0
"""[s] at the end of the flight over which the goal error is averaged."""
PX4_TRACKING = (
    "response_lag = 0.2", "response_lag_vertical = 0.04", "observe_positions = true"
)
"""As config/px4_sitl_swap.toml: PX4 SIH's attitude lag taken out of the feedback, and its
EKF's velocity replaced by the positions' (docs/tracking.md)."""
HELD_ERROR = 1.5
"""[m] on the truth, 2 s into PX4's own HOLD after the flight (its braking and wander: 0.2-1.2 m
measured)."""


@pytest.fixture(scope="module")
def px4(tmp_path_factory: pytest.TempPathFactory) -> Iterator[list[tuple[Px4, Truth]]]:
    """Instances 0 (home at the origin) and 1 (4 m east), ready for takeoff, with truth."""
    work = tmp_path_factory.mktemp("px4")
    started: list[Px4] = []
    truths: list[Truth] = []
    try:
        for i, east in enumerate((0.0, 4.0)):
            # each kept as soon as it exists: a Truth that cannot open still stops its PX4
            started.append(Px4(i, work / f"i{i}", east))
            truths.append(Truth(i))
        for vehicle in started:
            vehicle.wait_ready()
        yield list(zip(started, truths))
    finally:
        for truth in truths:
            truth.close()
        for vehicle in started:
            vehicle.stop()


def fleet_file(
    tmp: Path, vehicles: list[dict[str, Any]], station: Sequence[str] = (), **top: Any
) -> Path:
    return sitl_serve.fleet_file(tmp, vehicles, ORIGIN, MIN_SEPARATION,
                                 ['gps_correction = "position"', *PX4_TRACKING, *station], **top)


def vehicle(instance: int, goal: list[float]) -> dict[str, Any]:
    return {
        "url": f"udpin://0.0.0.0:{14540 + instance}",
        "system_id": instance + 1,
        "hover_thrust": HOVER_THRUST,
        "goal": goal,
    }


def px4_mode(instance: int, timeout: float = 5.0) -> str:
    """PX4's mode from its next HEARTBEAT on its MAVLink port (the station must be gone)."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    link = mavutil.mavlink_connection(f"udpin:0.0.0.0:{14540 + instance}")
    try:
        msg = link.recv_match(type="HEARTBEAT", blocking=True, timeout=timeout)
    finally:
        link.close()
    assert msg is not None, "no heartbeat"
    main, sub = (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF
    return {(4, 3): "HOLD", (4, 2): "TAKEOFF", (6, 0): "OFFBOARD", (4, 6): "LAND"}.get(
        (main, sub), f"main {main} sub {sub}"
    )


def serve(path: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "serve", str(path)],
        cwd=ROOT,
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        text=True,
    )


def goal_errors(
    truths: list[Truth], goals: list[list[float]], stderr: str
) -> tuple[list[float], list[float]]:
    """Per vehicle: the distance [m] from its goal of the truth's mean position over the
    flight's last `SETTLED` s, and its distance [m] 2 s into the HOLD that follows."""
    end = flight_end(stderr)
    time.sleep(max(0.0, end + 2.0 - time.time()))
    settled = [
        float(np.linalg.norm(mean_position(t, end - SETTLED, end) - g))
        for t, g in zip(truths, goals)
    ]
    held = [float(np.linalg.norm(t.latest() - g)) for t, g in zip(truths, goals)]
    return settled, held


def height(truth: Truth) -> float:
    """[m] above SIH's ground."""
    return float(truth.latest()[2] + ORIGIN[2] - GROUND_AMSL)


def test_sigterm_during_takeoff_holds(px4: list[tuple[Px4, Truth]], tmp_path: Path) -> None:
    _, truth = px4[1]
    if height(truth) > 0.3:
        pytest.skip("vehicle 1 is already in the air")
    # a take-off to 4 m stopped above 1.2 m: the vehicle is left in Hold inside the flight
    # area for the tests after this one (stopped at 0.4 m, its estimate read z = 0.07 m,
    # below the floor, and `serve` rightly kept it grounded: the swap flew without it,
    # 3.4-4.1 m short; landing it after the test left PX4 refusing to arm, "Resolve system
    # health failures first")
    proc = serve(fleet_file(tmp_path, [dict(vehicle(1, [0.0, 4.0, 4.0]), start=[0.0, 4.0, 4.0])]))
    try:
        deadline = time.monotonic() + 60
        while height(truth) < 1.2 and time.monotonic() < deadline:
            time.sleep(0.1)
        assert height(truth) >= 1.2, "never took off"
        proc.send_signal(__import__("signal").SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    mode = px4_mode(1)
    assert proc.returncode == 0, err[-2000:]
    assert mode == "HOLD"
    log = messages(err)
    assert any("SIGTERM received" in m for m in log)
    assert any("vehicle 0: taking off -> hold" in m for m in log)
    time.sleep(2.0)
    assert height(truth) < 3.5  # held where it was, not climbed on to 4 m


def test_one_vehicle_flies_to_a_goal_and_holds(
    px4: list[tuple[Px4, Truth]], tmp_path: Path
) -> None:
    _, truth = px4[0]
    goal = [1.0, 0.0, 2.0]
    proc = serve(fleet_file(tmp_path, [vehicle(0, goal)], duration=12.0))
    _, err = proc.communicate(timeout=150)
    mode = px4_mode(0)
    assert proc.returncode == 0, err[-3000:]
    assert mode == "HOLD"
    log = messages(err)
    # the station's planner plans with the margin (a planner built before the vehicles had
    # reported flew the swap 0.33 m apart on the truth)
    assert any("estimation margin" in m and "reported" in m and "planned separation" in m
               for m in log)
    [settled], [held] = goal_errors([truth], [goal], err)
    station = steady_state_errors(err)
    print(f"one vehicle: truth goal error {settled:.2f} m flying, {held:.2f} m held; "
          f"steady-state {station} m (station)")
    assert settled < TRUTH_SETTLED and held < HELD_ERROR
    # the station's steady-state error is printed, not asserted: 0.042, 0.079 and 0.11 m in
    # three runs of this test with `PX4_TRACKING` (0.056-0.067 m over 25-s flights; 0.10-0.18
    # before, docs/tracking.md), not yet within the goal tolerance (0.05 m, issue 25)


def test_two_vehicles_swap_places_with_separation_on_the_truth(
    px4: list[tuple[Px4, Truth]], tmp_path: Path
) -> None:
    goals = [[0.0, 4.0, 2.0], [0.0, 0.0, 2.0]]
    (_, truth0), (_, truth1) = px4
    path = fleet_file(
        tmp_path, [vehicle(0, goals[0]), vehicle(1, goals[1])], duration=25.0, goal_tolerance=0.1
    )
    t0 = time.monotonic()
    proc = serve(path)
    _, err = proc.communicate(timeout=180)
    t1 = time.monotonic()
    (tmp_path / "serve.log").write_text(err)  # kept by pytest for a look after a failure
    modes = [px4_mode(0), px4_mode(1)]
    assert proc.returncode == 0, err[-3000:]
    log = messages(err)
    flying = [m for m in log if "station: streaming -> flying" in m]
    assert flying, err[-3000:]
    separation = min_separation(truth0, truth1, t0, t1)
    settled, held = goal_errors([truth0, truth1], goals, err)
    station = steady_state_errors(err)
    print(
        f"swap: truth min separation {separation:.2f} m, goal errors {np.round(settled, 2)} m "
        f"flying, {np.round(held, 2)} m held; steady-state {station} m (station); exit "
        f"{proc.returncode}"
    )
    assert separation >= MIN_SEPARATION
    assert modes == ["HOLD", "HOLD"]
    assert max(settled) < GOAL_ERROR and max(held) < HELD_ERROR


CROSSING = 2.0
"""[m] the swap back is frozen once the two vehicles' truth is this close (they start 4 m
apart)."""
FREEZE = 1.5
"""[s] the whole station (every process of `serve`) frozen at the crossing."""


@pytest.mark.slow
def test_the_whole_station_frozen_at_the_crossing_is_resumed_with_separation_on_the_truth(
    px4: list[tuple[Px4, Truth]], tmp_path: Path
) -> None:
    """The swap back, the whole station (serve, its setpoint streamer and its planner) frozen
    with SIGSTOP for 1.5 s when the two vehicles are 2 m apart: each PX4's offboard-loss
    failsafe (Hold, set by the station) brakes it 0.5 s in, and once the station runs again
    both are resumed from where they are and reach their goals; SIH's truth keeps
    min_separation throughout."""
    from bench_faults import station_processes

    goals = [[0.0, 0.0, 2.0], [0.0, 4.0, 2.0]]
    (_, truth0), (_, truth1) = px4
    path = fleet_file(
        tmp_path, [vehicle(0, goals[0]), vehicle(1, goals[1])], duration=30.0, goal_tolerance=0.1
    )
    t0 = time.monotonic()
    log_path = tmp_path / "serve.log"
    with open(log_path, "w") as log_file:  # not a pipe: nothing reads it during the flight
        proc = subprocess.Popen([sys.executable, "-m", "gcs.cli", "serve", str(path)], cwd=ROOT,
                                stderr=log_file, stdout=subprocess.DEVNULL, text=True)
    frozen_at = None
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if float(np.linalg.norm(truth0.latest() - truth1.latest())) < CROSSING:
                frozen_at = time.monotonic()
                pids = station_processes(proc.pid)
                for pid in pids:
                    os.kill(pid, signal.SIGSTOP)
                time.sleep(FREEZE)
                for pid in pids:
                    os.kill(pid, signal.SIGCONT)
                break
            time.sleep(0.02)
        proc.wait(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    t1 = time.monotonic()
    err = log_path.read_text()
    assert frozen_at is not None, "the vehicles never came within the crossing distance"
    assert proc.returncode == 0, err[-3000:]  # 1 if a vehicle was not taken back
    log = messages(err)
    separation = min_separation(truth0, truth1, t0, t1)
    settled, _ = goal_errors([truth0, truth1], goals, err)
    failsafes = [m for m in log if "left offboard for HOLD" in m]
    resumed = [m for m in log if "resumed at t=" in m]
    print(f"frozen {FREEZE} s at the crossing ({frozen_at - t0:.1f} s in): truth min "
          f"separation {separation:.2f} m, goal errors {np.round(settled, 2)} m; "
          f"{len(failsafes)} failsafes, {len(resumed)} resumed")
    assert len(failsafes) == 2 and all("the station's outage" in m for m in failsafes)
    assert len(resumed) == 2
    assert max(settled) < GOAL_ERROR
    assert separation >= MIN_SEPARATION


def test_onboard_companions_fly_on_when_the_station_is_killed_mid_crossing(
    px4: list[tuple[Px4, Truth]], tmp_path: Path
) -> None:
    """Onboard execution (gcs.onboard): a zenoh router, one `swarm-gcs onboard` process per
    PX4, `serve` with `execution = "onboard"`. The two vehicles swap places; the station is
    SIGKILLed when their truth is `CROSSING` + 1 m apart, a new `serve` re-attaches, and
    its SIGTERM holds them. Separation and goals on SIH's truth."""
    (_, truth0), (_, truth1) = px4
    here = [truth0.latest(), truth1.latest()]
    goals = [[0.0, round(float(here[1][1])), 2.0], [0.0, round(float(here[0][1])), 2.0]]
    router = f"tcp/127.0.0.1:{free_tcp_port()}"
    path = fleet_file(tmp_path, [vehicle(0, goals[0]), vehicle(1, goals[1])],
                      ['execution = "onboard"', f'zenoh_connect = "{router}"',
                       'streamer = "inprocess"'], goal_tolerance=0.1)

    def start(*args: str, log: str) -> subprocess.Popen[bytes]:
        return subprocess.Popen([sys.executable, "-m", "gcs.cli", *args], cwd=ROOT,
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                stderr=(tmp_path / log).open("ab"))

    def log_of(name: str) -> list[str]:
        return messages((tmp_path / name).read_text())

    def wait(predicate: Any, timeout: float, what: str) -> None:
        for _ in range(int(timeout / 0.1)):  # bounded
            if predicate():
                return
            time.sleep(0.1)
        raise AssertionError(f"not within {timeout} s: {what}")

    procs = [start("router", "--listen", router, log="router.log")]
    try:
        time.sleep(0.5)
        companions = [start("onboard", str(path), "--drone", str(i), "--connect", router,
                            log=f"companion{i}.log") for i in range(2)]
        procs += companions
        t0 = time.monotonic()
        procs.append(station := start("serve", str(path), log="serve1.log"))
        wait(lambda: any("the flight starts" in m for m in log_of("serve1.log")), 60.0,
             "the station orders the start")
        wait(lambda: float(np.linalg.norm(truth0.latest() - truth1.latest())) < CROSSING + 1.0,
             40.0, "the vehicles close in")
        station.kill()
        station.wait(10)
        time.sleep(2.0)
        procs.append(again := start("serve", str(path), log="serve2.log"))
        wait(lambda: any("attached to the flight" in m for m in log_of("serve2.log")), 20.0,
             "the restarted station re-attaches")
        wait(lambda: all(float(np.linalg.norm(t.latest() - g)) < GOAL_ERROR
                         for t, g in zip((truth0, truth1), goals)), 60.0, "both goals")
        t1 = time.monotonic()
        again.send_signal(signal.SIGTERM)
        assert again.wait(30) == 0
        codes = []
        for c in companions:
            c.send_signal(signal.SIGTERM)
            codes.append(c.wait(30))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    separation = min_separation(truth0, truth1, t0, t1)
    print(f"onboard swap: truth min separation {separation:.2f} m")
    assert codes == [0, 0]
    assert separation >= MIN_SEPARATION
    assert [px4_mode(0), px4_mode(1)] == ["HOLD", "HOLD"]
    for i in range(2):
        assert any("the station is gone" in m for m in log_of(f"companion{i}.log"))


async def test_a_stall_of_the_station_hands_the_vehicle_to_its_failsafe(
    px4: list[tuple[Px4, Truth]], tmp_path: Path
) -> None:
    """In-process `serve` with the setpoint streamer in its loop (`streamer = "inprocess"`),
    the loop blocked for 2 s in flight: the watchdog stops the stream within `stall_timeout`,
    PX4's offboard-loss failsafe (Hold, which the station set) takes the vehicle instead of it
    flying the stale attitude; reported once (the station's doing), not lost, and resumed once
    the loop runs again. (With the default streamer process a blocked loop stops nothing.)"""
    from gcs.config.fleet import load_fleet_config

    _, truth = px4[0]
    home = [0.0, 0.0, 2.0]
    config = load_fleet_config(
        fleet_file(tmp_path, [vehicle(0, home)], ['streamer = "inprocess"'])
    )
    run = await stall_in_flight(
        config, truth.latest,
        # above home and at rest there: a vehicle still flying its approach through home brakes
        # from speed (1.25 m seen in CI), which is not what this measures
        ready=lambda: bool(np.linalg.norm(truth.latest()[:2] - home[:2]) < 0.3
                           and truth.speed() < 0.15),
        after=lambda: truth.speed(0.3), settle=4.0,
    )
    station = run.station
    assert run.ready, "never above home: the stall would measure RTL's return"
    assert station.log.stalls == 1
    assert station.log.lost == []
    # PX4's offboard-loss action is Hold (COM_OBL_RC_ACT = 5): reported once, the station's
    [(index, _, mode, cause)] = station.log.failsafes
    assert (index, mode, cause) == (0, "HOLD", "station")
    print(f"stall: moved {run.moved:.2f} m horizontally in the 2 s stall, "
          f"{run.after:.2f} m/s at its end; resumed {station.log.resumed}")
    # not flown open loop on a stale attitude (0.8 m/s and rising seen on main): the stale
    # attitude is flown for stall_timeout + COM_OF_LOSS_T (about 1 s, 0.18-1.25 m with the
    # tilt of the moment, 0.5-0.6 m/s reached), then Hold brakes it: at most 0.14-0.70 m/s (SIH's
    # velocity) in the stall's last 0.3 s in seven runs, still braking in some, where the stale
    # attitude would have it at 0.8 m/s and rising; that it is Hold is PX4's report above
    assert run.after < 1.0 and run.moved < 1.6
    assert [i for i, _ in station.log.resumed] == [0]
