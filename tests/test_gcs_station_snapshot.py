"""The station's published snapshot (fake vehicles, virtual time): what it says of each vehicle
and of the fleet, its events, its trail, its JSON; and the terminal live view drawn from it."""

from __future__ import annotations

import json
import math

import numpy as np
from rich.console import Console
from station_fakes import ScriptedPlanner, fake_station, line_scenario, wait_until
from virtual_time import VirtualClock, run_virtual

from flightmath.separation import closest_pairs
from gcs.results.live_view import LiveView
from gcs.station.operator.publisher import SNAPSHOT_PERIOD, TRAIL_PERIOD
from gcs.station.operator.snapshot import StationSnapshot


def test_the_snapshot_holds_each_vehicle_its_plan_and_the_fleet_figures() -> None:
    scenario = line_scenario(3, min_separation=0.3)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            assert gcs.snapshots.latest is None  # published from `connect` on, when watched
            gcs.snapshots.watch()
            await gcs.start()
            await wait_until(gcs, 2.05)
            snapshot = gcs.snapshots.publish()
            positions, velocities = gcs.states()
            assert snapshot.t == round(gcs.time(), 3) and snapshot.state == "flying"
            assert [v.state for v in snapshot.vehicles] == ["offboard"] * 3
            for v in snapshot.vehicles:
                assert np.allclose(v.position, positions[v.id], atol=6e-4)
                assert np.allclose(v.velocity, velocities[v.id], atol=6e-4)
                assert v.goal == gcs.mission.goal(v.id).tolist() and v.route == [v.goal]
                plan = gcs.fleet.plan_at(v.id, gcs.time())
                assert plan is not None and v.candidate == "full" and v.certified is True
                assert np.allclose(v.plan[0], plan.sample(gcs.time())[0], atol=6e-4)
                assert np.allclose(v.plan[-1], plan.positions[-1], atol=6e-4)
                assert v.tracking_error == round(gcs.log.tracking_errors[v.id][-1], 3)
                assert v.telemetry_age is not None and v.telemetry_age <= 0.03
                assert v.telemetry_rate is not None and abs(v.telemetry_rate - 50) < 3
            f = snapshot.figures
            (pair,), (d,) = closest_pairs(positions[None])  # 1 m apart in a line: a tie
            assert f.required == 0.3 and f.closest_pair == pair.tolist()
            assert f.closest_pair in ([0, 1], [1, 2]) and f.closest_distance == round(float(d), 3)
            assert f.replans == gcs.log.replans and f.deadline_misses == 0
            assert f.replan_p50 == round(float(np.median(gcs.log.plan_times)), 4)
            # the JSON readers get is this snapshot, nulls for what is unknown
            assert json.loads(snapshot.json) == json.loads(json.dumps(snapshot.as_dict()))
            fakes[2].kill()
            await wait_until(gcs, 4.0)
            late = gcs.snapshots.latest
            assert late is not None and late.seq > snapshot.seq
            assert late.vehicles[2].state == "lost" and late.vehicles[2].plan is None
            assert late.vehicles[2].telemetry_rate == 0.0
            texts = [e.text for e in late.events]
            assert "vehicle 2: offboard -> lost" in texts  # a state change, seen between two
            assert any(t.startswith("vehicle 2 LOST at t=") for t in texts)  # a logged error
            seqs = [e.seq for e in late.events]
            assert seqs == sorted(seqs) and len(set(seqs)) == len(seqs)
            json.loads(late.json)
            await gcs.finish()

    run_virtual(main)


def test_the_smallest_separation_is_kept_and_lost_vehicles_are_not_measured() -> None:
    scenario = line_scenario(3)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 0.5)
            first = gcs.snapshots.publish().figures.min_separation
            assert first is not None and abs(first - 1.0) < 0.02  # 1 m apart along y
            # vehicle 2 reported 0.25 m from vehicle 1 for a moment: the figure keeps it
            real = fakes[2].telemetry.position_ned.copy()
            fakes[2].telemetry.position_ned = fakes[1].telemetry.position_ned + [0, 0.25, 0]
            assert gcs.snapshots.publish().figures.min_separation == 0.25
            fakes[2].telemetry.position_ned = real
            again = gcs.snapshots.publish().figures
            assert again.min_separation == 0.25 and again.closest_distance > 0.9
            fakes[0].kill()
            await wait_until(gcs, 2.5)
            # vehicle 0 is lost: its frozen position is moved next to vehicle 1, not measured
            fakes[0].telemetry.position_ned = fakes[1].telemetry.position_ned.copy()
            snapshot = gcs.snapshots.publish()
            assert snapshot.figures.closest_pair == [1, 2]
            assert snapshot.figures.min_separation == 0.25
            await gcs.finish()

    run_virtual(main)


def test_snapshots_are_built_while_watched_and_the_trail_samples_the_path() -> None:
    scenario = line_scenario(2)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, _ = fake_station(scenario, clock, planner)
        async with gcs:
            await gcs.start()
            await wait_until(gcs, 1.0)
            assert gcs.snapshots.latest is None  # no reader, no work
            gcs.snapshots.watch()
            await wait_until(gcs, 4.0)
            trail = gcs.snapshots.trail()
            assert len(trail["t"]) == len(trail["positions"])
            assert 1.0 <= trail["t"][0] <= 1.0 + SNAPSHOT_PERIOD + 1e-6
            assert abs(len(trail["t"]) - 3.0 / TRAIL_PERIOD) <= 1
            steps = np.diff(trail["t"])
            assert np.all(steps >= TRAIL_PERIOD - 1e-9) and np.all(steps < TRAIL_PERIOD + 0.11)
            x = [sample[0][0] for sample in trail["positions"]]
            assert x[-1] > x[0] + 0.3  # flying north (to x = 1 m)
            await gcs.finish()

    run_virtual(main)


def text_of(view: LiveView) -> str:
    """The rendered view, runs of white space (the title wraps) collapsed to one space."""
    console = Console(record=True, width=120)
    console.print(view.render())
    return " ".join(console.export_text().split())


def test_the_live_view_draws_the_published_snapshot() -> None:
    scenario = line_scenario(3)
    planner = ScriptedPlanner(scenario.planner)

    async def main(clock: VirtualClock) -> None:
        gcs, fakes = fake_station(scenario, clock, planner)
        view = LiveView(gcs, scenario)
        assert "waiting for the station" in text_of(view)
        async with gcs:
            gcs.snapshots.watch()  # as `view.run()` does
            await gcs.start()
            await wait_until(gcs, 1.5 + SNAPSHOT_PERIOD / 2)
            snapshot: StationSnapshot | None = gcs.snapshots.latest
            assert snapshot is not None
            text = text_of(view)
            f = snapshot.figures
            assert f"t = {snapshot.t:.1f} s" in text
            assert f"min separation so far {f.min_separation:.3f} m (delta 0.3)" in text
            assert f"replan {f.last_replan * 1e3:.1f} ms" in text and "misses 0" in text
            assert "uncertified 0" in text and "messages lost 0" in text
            assert "to goal [m]" in text  # units survive rich markup
            for v in snapshot.vehicles:
                assert f"{math.dist(v.position, v.goal):.3f}" in text
            assert text.count("OFFBOARD") == 3 and text.count("offboard") == 3
            assert f"{snapshot.t:.1f}/5.0 s" in text
            assert view.min_separation == f.min_separation
            await gcs.finish()

    run_virtual(main)
