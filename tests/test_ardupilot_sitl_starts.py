"""No ArduCopter SITL crash in 6 starts of the station's connect sequence (the heartbeat that
names the autopilot, SET_MESSAGE_INTERVAL for every stream, the parameters): a NaN in a
command parameter killed SITL with a floating point exception in 5 of 6 starts, which 6 starts
all miss with a chance of (1/6)^6 = 2e-5. Three instances at a time (2, 3 and 4), each fresh;
the connect ends early (GPS is not in use yet: the vehicle is reported not ready) and the
instance must still be alive a second later. Skipped where ../shared/arducopter-sitl is absent;
about 10 s.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest
from ardupilot_sitl import SKIP_REASON, ArduCopter, available

from gcs.vehicles.autopilots import ArduPilot, VehicleNotReadyError
from gcs.vehicles.link import VehicleLink

pytestmark = [
    pytest.mark.skipif(not available(), reason=SKIP_REASON),
    pytest.mark.timeout(180),
]

STARTS = 6
INSTANCES = (2, 3, 4)


async def connect_once(copter: ArduCopter) -> str:
    """The station's connect sequence against a fresh instance; what it ended with."""
    link = VehicleLink(
        0, f"udpin://0.0.0.0:{copter.port}", copter.system_id, connect_timeout=15.0,
        ready_timeout=1.0,
    )  # fmt: skip
    try:
        await link.connect()
        outcome = "ready"
    except VehicleNotReadyError as e:
        outcome = e.missing
    finally:
        await link.stop()
    assert isinstance(link.autopilot, ArduPilot)
    return outcome


async def test_no_sitl_crash_in_six_starts(tmp_path: Path) -> None:
    outcomes: list[str] = []
    for round_ in range(STARTS // len(INSTANCES)):
        copters: list[ArduCopter] = []
        try:
            for i in INSTANCES:  # each kept as soon as it starts: one that fails stops the rest
                copters.append(ArduCopter(i, tmp_path / f"r{round_}i{i}"))
            outcomes += await asyncio.gather(*(connect_once(c) for c in copters))
            await asyncio.sleep(1.0)
            dead = [(c.instance, c.process.poll(), c.log_path) for c in copters if not c.alive()]
            assert not dead, f"SITL died after the station's connect: {dead}"
        finally:
            for copter in copters:
                copter.stop()
    print(f"{len(outcomes)} SITL starts, none crashed; the connect ended with {set(outcomes)}")
    assert len(outcomes) == STARTS
