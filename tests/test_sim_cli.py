"""`swarm-gcs vehicles`: arguments, scenarios, a timed run, and a clean stop on SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import csv
import os
import signal
import socket
import subprocess
import sys
import time

import pytest
from conftest_sim import ROOT, free_base_port

from gcs.cli.main import main
from sim import cli
from sim.spawns import grid_spawns


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    cli.configure(parser)
    return parser.parse_args(argv)


def test_grid_spawns() -> None:
    spawns = grid_spawns(5)
    assert len(spawns) == 5 and all(s.position_ned[2] == -1.0 for s in spawns)
    positions = [s.position_ned for s in spawns]
    assert len(set(positions)) == 5
    assert min(
        ((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2) ** 0.5
        for i, a in enumerate(positions)
        for b in positions[i + 1 :]
    ) == 1.0
    assert all(s.position_ned[2] == 0.0 and not s.airborne for s in grid_spawns(3, airborne=False))


def test_bad_arguments_exit_2(tmp_path, capsys) -> None:
    assert cli.run(_parse([])) == 2
    assert "either a SCENARIO" in capsys.readouterr().err
    assert cli.run(_parse(["--count", "0"])) == 2
    assert cli.run(_parse([str(tmp_path / "nope.toml")])) == 2


def test_timed_run_writes_truth_log(tmp_path) -> None:
    log = tmp_path / "truth.csv"
    port = free_base_port(3)
    args = _parse(
        ["--count", "3", "--base-port", str(port), "--truth-log", str(log), "--duration", "1.0",
         "--spawn", "ground"]
    )
    assert cli.run(args) == 0
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    assert {r["sysid"] for r in rows} == {"1", "2", "3"}
    assert len(rows) >= 3 * 48
    assert all(r["armed"] == "0" and float(r["z"]) == 0.0 for r in rows)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_cleanly(tmp_path, sig: signal.Signals) -> None:
    port = free_base_port(2)
    log = tmp_path / "truth.csv"
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", port))
    listener.settimeout(10.0)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim.cli", "--count", "2", "--base-port", str(port),
         "--truth-log", str(log)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        data, _ = listener.recvfrom(4096)  # the vehicle is up and sending
        assert data[0] == 0xFD  # MAVLink 2
        time.sleep(0.3)
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=10.0)
    finally:
        listener.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5.0)
    assert proc.returncode == 0, err
    assert "2 vehicles" in out
    assert "Traceback" not in err
    with open(log, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) >= 2 * 10 and {r["sysid"] for r in rows} == {"1", "2"}


def test_dispatcher_runs_vehicles() -> None:
    """`swarm-gcs vehicles ...` through the dispatcher (gcs.cli.main.main)."""
    port = free_base_port(2)
    assert main(["vehicles", "--count", "2", "--base-port", str(port), "--duration", "0.3"]) == 0


def test_300_vehicles_run(capsys) -> None:
    # System ids wrap past 254 (each vehicle has its own port), so vehicle 255 does not crash.
    port = free_base_port(300)
    assert cli.run(_parse(["--count", "300", "--base-port", str(port), "--duration", "0.2"])) == 0
    out = capsys.readouterr().out
    assert f"300 vehicles: sysid 1..254 -> udp 127.0.0.1:{port}..{port + 299}" in out
