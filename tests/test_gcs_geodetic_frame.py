"""One fleet frame from global positions, and the estimation margin on the separation."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from gcs.config.vehicles import VehicleConfig
from gcs.estimation.geodetic_frame import fleet_to_geodetic, geodetic_to_fleet
from gcs.estimation.margin import estimation_margin
from gcs.streaming.frame import VehicleFrame
from gcs.vehicles.session import Telemetry

ORIGIN = (47.397742, 8.545594, 489.4)


def test_four_metres_east_is_four_metres_east() -> None:
    # run-px4's example: PX4_HOME_LON=8.54564714 is 4 m east of the default home
    p = geodetic_to_fleet(47.397742, 8.54564714, 491.4, ORIGIN)
    assert np.allclose(p, [0.0, 4.0, 2.0], atol=0.02)


@given(
    st.floats(-500, 500), st.floats(-500, 500), st.floats(-50, 100)
)
def test_round_trip(x: float, y: float, z: float) -> None:
    back = geodetic_to_fleet(*fleet_to_geodetic([x, y, z], ORIGIN), ORIGIN)
    assert np.allclose(back, [x, y, z], atol=1e-6)


def test_with_an_origin_positions_come_from_the_global_position_not_the_local_one() -> None:
    """Two PX4s whose EKF origins differ by 0.7 m: their local positions disagree, their global
    ones do not."""
    here = fleet_to_geodetic([1.0, 2.0, 2.0], ORIGIN)
    a = Telemetry(position_ned=np.array([0.7, 0.0, -2.0]), velocity_ned=np.array([0.1, 0, 0.2]),
                  global_position=here)  # fmt: skip
    b = Telemetry(position_ned=np.array([0.0, 0.0, -2.0]), velocity_ned=np.zeros(3),
                  global_position=here)  # fmt: skip
    vehicles = [VehicleConfig("x", 1, origin=ORIGIN), VehicleConfig("y", 2, origin=ORIGIN)]
    (pa, va), (pb, _) = VehicleFrame(vehicles[0]).state(a), VehicleFrame(vehicles[1]).state(b)
    assert np.allclose(pa, [1.0, 2.0, 2.0], atol=1e-6) and np.allclose(pa, pb)
    assert np.allclose(va, [0.1, 0.0, -0.2])  # NED velocity, z flipped
    # without an origin: local NED plus the offset, as before
    local = VehicleFrame(VehicleConfig("x", 1, offset=np.array([1.0, 0, 0])))
    assert np.allclose(local.state(a)[0], [1.7, 0.0, 2.0])


def test_the_margin_is_the_two_largest_uncertainties_reported_or_configured() -> None:
    margin = estimation_margin([0.29, math.nan, 0.1], configured=0.4)
    assert math.isclose(margin.margin, 0.69)
    assert margin.reported == (True, False, True)
    assert "0: 0.29 m reported" in margin.describe() and "1: 0.40 m configured" in margin.describe()
    assert estimation_margin([0.2], 0.0).margin == 0.2


def test_the_gps_correction_follows_the_gps_on_average() -> None:
    """An EKF 0.4 m south, 0.3 m west and 0.5 m low, a GPS with PX4 SIH's noise at 8 Hz
    (0.2 m per axis horizontally, 0.5 m vertically): within 0.1 m after 30 s."""
    from gcs.estimation.gps_correction import GpsCorrection

    origin = ORIGIN
    truth = np.array([3.0, 1.0, 2.0])
    estimate = fleet_to_geodetic(truth - [0.4, 0.3, 0.5], origin)
    rng = np.random.default_rng(3)
    position, altitude = GpsCorrection("position"), GpsCorrection("altitude")
    for k in range(240):
        fix = fleet_to_geodetic(truth + rng.normal(0.0, [0.2, 0.2, 0.5]), origin)
        position.observe(k / 8.0, fix, estimate)
        altitude.observe(k / 8.0, fix, estimate)
    assert np.abs(position.value - [0.4, 0.3, 0.5]).max() < 0.1
    assert np.abs(altitude.value - [0.0, 0.0, 0.5]).max() < 0.1
    before = position.value.copy()
    glitch = fleet_to_geodetic(truth + [5.0, 0.0, 0.0], origin)
    for k in range(24):  # 3 s of glitches, then 2-D fixes: none followed
        assert (position.observe(30.0 + k / 8.0, glitch, estimate) == before).all()
    wrong = fleet_to_geodetic(truth + [2.0, 0.0, 0.0], origin)
    assert (position.observe(33.0, wrong, estimate, fix_type=2) == before).all()
    # the next 3-D fix after the gap is one sample of 1/8 s, not the whole correction
    after = position.observe(33.125, wrong, estimate)
    assert np.abs(after - before).max() < 0.2


def test_the_gps_correction_is_added_to_the_global_position_not_the_local_one() -> None:
    here = fleet_to_geodetic([1.0, 2.0, 3.0], ORIGIN)
    correction = np.array([0.1, -0.2, 0.3])
    a = Telemetry(position_ned=np.array([1.0, 2.0, -3.0]), velocity_ned=np.zeros(3),
                  global_position=here, gps_correction=correction)  # fmt: skip
    geodetic = VehicleFrame(VehicleConfig("x", 1, origin=ORIGIN))
    assert np.allclose(geodetic.state(a)[0], [1.1, 1.8, 3.3], atol=1e-6)
    local = VehicleFrame(VehicleConfig("x", 1))
    assert np.allclose(local.state(a)[0], [1.0, 2.0, 3.0])  # no GPS frame, no correction


def test_the_default_planner_plans_with_the_margin_and_a_handed_in_one_is_kept() -> None:
    """`serve` and `sim` let the station build its planner after the vehicles have reported
    their accuracy: a planner built before then flew PX4 SITL 0.33 m apart on the truth."""
    from station_fakes import ScriptedPlanner, fake_station, line_scenario
    from virtual_time import VirtualClock, run_virtual

    scenario = line_scenario(2)

    def build(planner: object) -> object:
        return run_virtual(lambda clock: built_with(planner, clock))

    async def built_with(planner: object, clock: VirtualClock) -> object:
        gcs, fakes = fake_station(
            scenario,
            clock,
            planner,
            planner_process=False,
            position_uncertainty=0.4,
            tracking_margin=0.1,
        )
        await gcs.connect()
        fakes[0].telemetry.position_accuracy = 0.29  # fake 1 reports nothing: 0.4 configured
        gcs._build_planner()
        built = gcs.planner
        await gcs.stop()
        return built

    built = build(None)
    assert math.isclose(built.planner.config.min_separation, 0.3 + 0.1 + 0.69)  # type: ignore[attr-defined]
    given = ScriptedPlanner(scenario.planner)
    assert build(given) is given

    class Taking(ScriptedPlanner):  # an onboard planner: it applies the margin per drone
        taken: list[float] = []

        def take_uncertainty(self, uncertainty: float) -> None:
            self.taken.append(uncertainty)

    taking = Taking(scenario.planner)
    assert build(taking) is taking and taking.taken == [0.69]
