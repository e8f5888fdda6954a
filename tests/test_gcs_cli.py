"""The command lines: bad input is a clear error (exit 2) before any vehicle is touched, and
Ctrl-C stops `sim` cleanly."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from gcs.cli.main import main

ROOT = Path(__file__).resolve().parents[1]


def test_sim_rejects_a_bad_scenario_before_flying(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration = 5.0\n[[drones]]\nstart = [0, 0]\ngoal = [1, 1, 1]\n')
    assert main(["sim", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: drones[0].start: expected a list of 3 finite numbers" in err
    assert not (tmp_path / "out").exists()


def test_sim_rejects_a_bad_override(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = ROOT / "config" / "scenarios" / "seed_custom.toml"
    assert main(["sim", str(scenario), "--set", "planner.horizont=3"]) == 2
    assert "<override>: planner.horizont" in capsys.readouterr().err


def test_serve_rejects_a_bad_fleet_before_touching_a_vehicle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a "vehicle" listening where the fleet file points: it must receive nothing
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as vehicle:
        vehicle.bind(("127.0.0.1", 0))
        port = vehicle.getsockname()[1]
        vehicle.settimeout(0.3)
        fleet = tmp_path / "fleet.toml"
        fleet.write_text(
            f'[[vehicles]]\nurl = "udpout://127.0.0.1:{port}"\nsystem_id = 1\n'
            "goal = [1.0, 0.0, 2.0]\n\n[planner]\nreplan_period = 9.0\n"
        )
        assert main(["serve", str(fleet)]) == 2
        with pytest.raises(TimeoutError):
            vehicle.recvfrom(2048)
    err = capsys.readouterr().err
    assert f"{fleet}: planner: expected settings that work together" in err
    assert "replan_period must not exceed horizon * dt" in err


def test_serve_rejects_a_missing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["serve", str(tmp_path / "nope.toml")]) == 2
    assert "nope.toml: <file>: expected a readable UTF-8 TOML file" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("udpin://127.0.0.1:99999", "a port in 1..65535"),
        ("udp://:14540", "MAVSDK 4 no longer opens udp://"),
        ("udpin://no-such-host.invalid:14540", "a host that resolves"),
    ],
)
def test_serve_rejects_a_url_mavsdk_cannot_open(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], url: str, expected: str
) -> None:
    """Each used to pass and end in an uncaught MavsdkConnectionError naming no vehicle."""
    fleet = tmp_path / "fleet.toml"
    fleet.write_text(f'[[vehicles]]\nurl = "{url}"\nsystem_id = 1\ngoal = [1.0, 0.0, 2.0]\n')
    assert main(["serve", str(fleet)]) == 2
    err = capsys.readouterr().err
    assert f"{fleet}: vehicles[0].url: expected " in err and expected in err and url in err


def test_sim_rejects_a_bad_base_port(capsys: pytest.CaptureFixture[str]) -> None:
    scenario = ROOT / "config" / "scenarios" / "seed_custom.toml"
    assert main(["sim", str(scenario), "--base-port", "99", "--no-live"]) == 2
    assert "--base-port 99: expected a port in 1024.." in capsys.readouterr().err


def test_ctrl_c_of_sim_stops_its_processes_and_says_where_the_truth_is(tmp_path: Path) -> None:
    """Ctrl-C reaches the whole process group: the simulator's and the planner's processes
    leave it to `swarm-gcs sim`, which stops them and exits 130 without a traceback."""
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "sim", str(ROOT / "config/scenarios/seed_custom.toml"),
         "--no-live", "--out", str(out)],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True,  # its own group, as a terminal's foreground job
    )  # fmt: skip
    try:
        truth = out / "truth.csv"
        deadline = time.monotonic() + 60.0
        while not (truth.exists() and truth.stat().st_size > 10_000):  # the fleet steps
            assert proc.poll() is None and time.monotonic() < deadline, "the sim did not start"
            time.sleep(0.1)
        os.killpg(proc.pid, signal.SIGINT)
        output, _ = proc.communicate(timeout=30.0)
        for _ in range(50):  # the group empties once the children have exited
            try:
                os.killpg(proc.pid, 0)
            except ProcessLookupError:
                break
            time.sleep(0.1)
        else:
            raise AssertionError("a process of the sim's group outlived it")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10.0)
    assert proc.returncode == 130, output[-2000:]
    assert f"interrupted: no summary; the truth and the .tlogs flown so far are in {out}" in output
    assert "Traceback" not in output
    assert not (out / "summary.json").exists() and truth.stat().st_size > 10_000


def test_onboard_execution_refuses_what_it_cannot_do_rather_than_ignore_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The console does not show an onboard fleet yet, and the companions plan and stream
    themselves: asked for, they are refused (exit 2, naming the option), not silently left out."""
    scenario = ROOT / "config" / "scenarios" / "seed_custom.toml"
    assert main(["sim", str(scenario), "--execution", "onboard", "--console", "127.0.0.1:0",
                 "--planners", "processes"]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert "--console, --planners: not available with --execution onboard" in err
    fleet = tmp_path / "fleet.toml"
    fleet.write_text('name = "onboard"\n[station]\nexecution = "onboard"\nzenoh = false\n'
                     '[[vehicles]]\nurl = "udpin://127.0.0.1:14999"\nsystem_id = 1\n'
                     "start = [0.0, 0.0, 1.5]\ngoal = [1.0, 0.0, 1.5]\n")  # fmt: skip
    assert main(["serve", str(fleet), "--console", "127.0.0.1:0"]) == 2
    assert "--console: not available with [station] execution = \"onboard\"" in (
        capsys.readouterr().err)
