"""Recovery on virtual time: a vehicle whose failsafe the station's outage caused (its link out
both ways for a second: its offboard-loss failsafe holds) is resumed from where it is once the
link is back, and reaches its goal; one a pilot or another ground station took over is never
taken back, nor one switched to another mode after its failsafe; `resume_after_failsafe =
false` leaves them all out."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from station_fakes import ScriptedPlanner, fake_station, line_scenario, wait_until
from virtual_time import VirtualClock, run_virtual

from gcs.station.recovery import STATION
from gcs.vehicles.session import LinkState

OFFBOARD_TIMEOUT = 0.5  # the fakes' COM_OF_LOSS_T [s]
OUTAGE = 1.0  # [s] the link is out both ways this long (less than lost_timeout)


def blackout_then_back(fake, seconds: float):  # type: ignore[no-untyped-def]
    """The link of `fake` out both ways for `seconds` (no telemetry, no setpoints)."""

    async def outage() -> None:
        import asyncio

        fake.kill()
        await asyncio.sleep(seconds)
        fake.revive()

    return outage()


@pytest.mark.parametrize("outage", [OUTAGE, 2.5])
def test_a_failsafe_after_the_links_outage_is_resumed_and_the_goal_reached(
    caplog: pytest.LogCaptureFixture, outage: float
) -> None:
    """An outage shorter than lost_timeout (1.5 s), and a longer one (the vehicle is declared
    lost, then its telemetry comes back in HOLD: a failsafe from where it is now)."""
    scenario = line_scenario(duration=12.0)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner, offboard_timeout=OFFBOARD_TIMEOUT)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            await blackout_then_back(fakes[1], outage)
            assert fakes[1].mode == "HOLD"  # its own failsafe, 0.5 s into the outage
            await wait_until(gcs, 1.0 + outage + 1.5)
            assert gcs.log.resumed and gcs.log.resumed[0][0] == 1
            assert gcs.active()[1] and fakes[1].mode == "OFFBOARD"
            await wait_until(gcs, scenario.duration)
            where, _ = gcs.state_of(1)
            await gcs.finish()
        [(vehicle, t, mode, cause)] = gcs.log.failsafes
        assert (vehicle, mode, cause) == (1, "HOLD", STATION)
        assert 1.0 + outage <= t < 1.0 + outage + 0.1  # seen when the telemetry came back
        assert [e.vehicle for e in gcs.log.lost] == ([1] if outage > 1.5 else [])
        [(_, resumed_at)] = gcs.log.resumed
        assert t < resumed_at < t + 1.0
        assert fakes[1].commands == ["offboard", "resume", "offboard", "hold"]
        assert np.linalg.norm(where - scenario.drones[1].goal) < scenario.goal_tolerance + 0.05
        # the request after the resumption plans it again, from where it was held
        after = [r for r in planner.requests if r.t0 - 0.4 > resumed_at]
        assert after and all(r.active is not None and r.active[1] for r in after)

    with caplog.at_level(logging.WARNING, logger="gcs.station.recovery"):
        run_virtual(main)
    assert any("resumed at t=" in m and "replanned from where it is" in m
               for m in caplog.messages)


@pytest.mark.parametrize("how", ["pilot", "pilot after a short pause", "switched after",
                                 "disabled"])
def test_a_takeover_is_never_overridden_and_resumption_can_be_turned_off(how: str) -> None:
    """"pilot after a short pause": the link paused 0.3 s, shorter than the vehicle's 0.5 s
    offboard-loss timeout (no failsafe of its own), and then a pilot switched it to Hold: that
    Hold is not the station's (in CI, a 0.28 s pause under load once made it so)."""
    scenario = line_scenario(duration=6.0)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(
            scenario, clock, planner, offboard_timeout=OFFBOARD_TIMEOUT,
            resume_after_failsafe=how != "disabled",
        )  # fmt: skip
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            if how == "pilot":  # the link is fine: someone switched it
                fakes[1].failsafe("HOLD")
            elif how == "pilot after a short pause":
                await blackout_then_back(fakes[1], 0.3)
                assert fakes[1].mode == "OFFBOARD"  # too short for its own failsafe
                fakes[1].failsafe("HOLD")
            else:
                await blackout_then_back(fakes[1], OUTAGE)
                if how == "switched after":  # a pilot took it over while it was out
                    fakes[1].failsafe("POSCTL")
            await wait_until(gcs, scenario.duration)
            await gcs.finish()
        [(vehicle, _, mode, cause)] = gcs.log.failsafes
        # found in another mode than its braking after the outage: someone switched it there
        assert vehicle == 1 and cause == (STATION if how == "disabled" else "other")
        assert gcs.log.resumed == [] and "resume" not in fakes[1].commands
        assert fakes[1].commands == ["offboard"]  # not fought, not held at the end
        assert fakes[1].state is not LinkState.OFFBOARD

    run_virtual(main)

