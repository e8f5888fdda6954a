"""A mixed fleet under `swarm-gcs serve`: one ArduCopter SITL (instance 0) and one PX4 SITL
(SIH, instance 5, 4 m east) swap places, each driven through its own autopilot adapter, with
the separation checked on the simulators' truth (ArduCopter's SIM_STATE, SIH's
HIL_STATE_QUATERNION) in one fleet frame. Skipped unless both ../shared/arducopter-sitl and
../shared/px4-sitl are there; about 100 s.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import px4_sitl
import pytest
from ardupilot_sitl import (
    MIN_SEPARATION,
    ORIGIN,
    ArduCopter,
    Observer,
    Sample,
    fleet_file,
    flight_end,
    mean_position,
    messages,
    min_separation,
    serve,
    vehicle,
)
from ardupilot_sitl import SKIP_REASON as ARDU_SKIP
from ardupilot_sitl import available as ardu_available

pytestmark = [
    pytest.mark.skipif(not ardu_available(), reason=ARDU_SKIP),
    pytest.mark.skipif(not px4_sitl.available(), reason=px4_sitl.SKIP_REASON),
    pytest.mark.timeout(300),
]

PX4_INSTANCE = 5
"""Clear of the instances the PX4 tests use (0 and 1): port 14545, truth on 19415."""
PX4_HOVER_THRUST = 0.49
GOAL_ERROR = 1.0
"""[m] on the truth, mean over the flight's last 3 s (PX4's own estimate wanders in SIH)."""
SIH_UP = px4_sitl.ORIGIN[2] - ORIGIN[2]
"""[m] px4_sitl's truth is relative to SIH's ground (489.4 m AMSL), ours to ArduCopter's."""


@pytest.fixture(scope="module")
def fleet(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[tuple[Observer, px4_sitl.Truth]]:
    work = tmp_path_factory.mktemp("mixed")
    copter = ArduCopter(0, work / "ardu")
    px4 = px4_sitl.Px4(PX4_INSTANCE, work / "px4", east=4.0)
    observer = truth = None
    try:
        observer = Observer(0)
        truth = px4_sitl.Truth(PX4_INSTANCE)
        px4.wait_ready()
        yield observer, truth
    finally:
        if truth is not None:
            truth.close()
        if observer is not None:
            observer.close()
        px4.stop()
        copter.stop()


def px4_samples(truth: px4_sitl.Truth) -> list[Sample]:
    """SIH's truth in our fleet frame (ArduCopter's ground at z = 0)."""
    up = np.array([0.0, 0.0, SIH_UP])
    return [Sample(s.t, s.wall, s.position + up) for s in truth.samples]


def test_ardupilot_and_px4_swap_places_with_separation_on_the_truth(
    fleet: tuple[Observer, px4_sitl.Truth], tmp_path: Path
) -> None:
    observer, truth = fleet
    goals = [[0.0, 4.0, 3.0], [0.0, 0.0, 3.0]]
    px4 = {
        "url": f"udpin://0.0.0.0:{14540 + PX4_INSTANCE}",
        "system_id": PX4_INSTANCE + 1,
        "hover_thrust": PX4_HOVER_THRUST,
        "goal": goals[1],
    }
    path = fleet_file(tmp_path, [vehicle(0, goals[0]), px4], duration=25.0)
    text = path.read_text().replace("[station]\n", "[station]\ngps_altitude_correction = true\n")
    path.write_text(text)
    t0 = time.monotonic()
    code, err = serve(path, timeout=240)
    t1 = time.monotonic()
    assert code == 0, err[-3000:]
    log = messages(err)
    assert any("vehicle 0: autopilot ArduPilot" in m for m in log)
    assert any("vehicle 1: autopilot PX4" in m for m in log)
    px4_truth = px4_samples(truth)
    separation = min_separation(observer.truth, px4_truth, t0, t1)
    end = flight_end(err)
    errors = [
        float(np.linalg.norm(mean_position(samples, end - 3.0, end) - np.array(goal)))
        for samples, goal in ((observer.truth, goals[0]), (px4_truth, goals[1]))
    ]
    time.sleep(1.0)
    print(
        f"mixed swap: truth min separation {separation:.2f} m, goal errors "
        f"{[round(e, 2) for e in errors]} m (ArduPilot, PX4; truth); exit {code}, ArduPilot "
        f"then {observer.mode_name}; {json.dumps([m for m in log if 'done:' in m])}"
    )
    assert separation >= MIN_SEPARATION
    assert max(errors) <= GOAL_ERROR
    assert observer.mode_name == "BRAKE"
