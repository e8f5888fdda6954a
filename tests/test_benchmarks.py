"""Benchmarks that cannot rot: each script in benchmarks/ runs its --quick mode (seconds) as
a subprocess and must print JSON with exactly the fields its docstring's "Fields:" list
documents (the one place they are written; nested fields as `name.sub` or `name.{a,b}`).
Unit tests never assert on wall time: the figures are the scripts' to print."""

from __future__ import annotations

import ast
import json
import re
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
NAME = re.compile(r"[a-z_][a-z0-9_]*(\.([a-z0-9_]+|\{[a-z0-9_]+(,[a-z0-9_]+)*\}))?")


def documented_fields(script: Path, heading: str = "Fields") -> set[str]:
    """The dotted field names of the script docstring's "Fields" list (or another heading's):
    bullets "- name[, name ...]: description", continued on indented lines."""
    doc = ast.get_docstring(ast.parse(script.read_text()))
    assert doc is not None and f"\n{heading}" in doc, f"{script.name}: no {heading} list"
    lines = doc.split(f"\n{heading}", 1)[1].splitlines()[1:]
    bullets: list[str] = []
    for line in lines:
        if line.startswith("  ") and bullets:  # a bullet's next line
            bullets[-1] += " " + line.strip()
            continue
        if not line.startswith("- "):
            break
        bullets.append(line)
    fields: set[str] = set()
    for line in bullets:
        names, sep, _ = line[2:].partition(": ")
        names = re.sub(r"\{[^}]*\}", lambda m: m.group(0).replace(" ", ""), names)
        assert sep, f"{script.name}: {line!r} is not '- name[, name]: description'"
        for name in names.split(", "):
            assert NAME.fullmatch(name), f"{script.name}: {name!r} is not a field name"
            head, _, tail = name.partition(".")
            subs = tail.strip("{}").split(",") if tail else []
            fields.update([f"{head}.{s}" for s in subs] or [head])
    assert fields, f"{script.name}: an empty Fields list"
    return fields


def flat(row: dict[str, Any], prefix: str = "") -> set[str]:
    """The dotted names of a JSON object's fields (nested objects' fields as `name.sub`)."""
    out: set[str] = set()
    for key, value in row.items():
        if isinstance(value, dict):
            out |= flat(value, f"{prefix}{key}.")
        else:
            out.add(prefix + key)
    return out


def check_planner(rows: list[dict[str, Any]], tmp: Path) -> None:
    [row] = rows
    assert row["replans"] == 2 and row["fallbacks"] <= 2 * row["drones"]


def check_sim(rows: list[dict[str, Any]], tmp: Path) -> None:
    assert [r["vehicles"] for r in rows] == [1, 10]
    assert all(r["realtime_tx_packets_per_s"] > 0 for r in rows)


def check_scale(rows: list[dict[str, Any]], tmp: Path) -> None:
    assert len(rows) == 4  # every kind
    assert all(r["rounds"] == 2 and r["truncated"] and r["violations"] == 0 for r in rows)
    assert (tmp / "scale.png").stat().st_size > 0


def check_centralised(rows: list[dict[str, Any]], tmp: Path) -> None:
    [row] = rows
    assert row["rounds"] == 2 and row["rounds_compared"] == 2 and row["coupled_pairs_mean"] > 0
    # One coupled pair, converged: the ADMM's plans cost what the optimum costs.
    assert row["ratio"] == pytest.approx(1.0, abs=1e-3)
    assert row["cost_flown"] >= row["cost_admm"]


def check_envelope(rows: list[dict[str, Any]], tmp: Path) -> None:
    [row] = rows
    assert row["scenario"] == "seed-custom" and row["uncertified"] == 0
    assert row["min_separation"] >= 0.4 - 1e-3 and row["replan_ms_p50"] > 0


def check_zenoh(rows: list[dict[str, Any]], tmp: Path) -> None:
    [row] = rows
    assert row["rounds"] == 3 and row["one_way_latency_ms"] > 0
    assert row["messages_per_round_per_drone"] > 0 and row["plan_bytes_per_drone"] > 0


def check_console(rows: list[dict[str, Any]], tmp: Path) -> None:
    assert [r["console"] for r in rows] == [False, True]
    plain, console = rows
    assert plain["state_bytes"] is None and console["state_bytes"] > 0
    assert console["snapshot_build_ms"]["p50"] > 0 and console["browser_cpu_fraction"] > 0
    assert all(r["setpoint_rate_hz"] > 0 for r in rows)


def check_fuzz(rows: list[dict[str, Any]], tmp: Path) -> None:
    case, total = rows
    assert total["total"]["cases"] == 1 and total["total"]["crashes"] == 0
    assert not case["area_failures"] and case["separation_excess"] <= 1e-6


CHROMIUM = Path("/usr/bin/chromium")
NEEDS = {"bench_console": (not CHROMIUM.exists(), f"no browser: {CHROMIUM} is missing "
                           "(Debian: apt-get install -y chromium, as .ci/run does as root)")}
"""Benchmarks whose quick mode needs what the machine may lack: (missing, why)."""

def check_streamer(rows: list[dict[str, Any]], tmp: Path) -> None:
    [row] = rows
    assert row["streamer"] == "process" and row["streamer_cpu"] > 0
    assert row["setpoint_rate_hz"] > 0 and row["latency_ms"]["p50"] is not None


def check_faults(rows: list[dict[str, Any]], tmp: Path) -> None:
    [row] = rows
    assert row["exit"] == 0 and [c[0] for c in row["caused"]] == ["freeze-main"]
    # the main process really stopped; its streamer did not
    assert row["longest_stall"]["station"] >= 0.4 > row["longest_stall"]["streamer"]


def check_braking(rows: list[dict[str, Any]], tmp: Path) -> None:
    [row] = rows
    assert row["kind"] == "sim" and row["runs"] == 1  # one north
    lines = Path(row["runs_file"]).read_text().splitlines()
    assert len(lines) == 2 and "fits" in json.loads(lines[-1])
    # the simulator's Hold as measured in the 16 runs behind braking.py's SIMULATOR (README:
    # onset 0.52-0.56 s, 1.22 m from 1 m/s, 2 mm aside); one run cannot pin the fit's delay
    # against its deceleration, but the fit holds the run within its tolerance
    run = json.loads(lines[0])["truth"]
    assert 0.45 <= run["delay"] <= 0.65 and 1.0 <= run["stop_distance"] <= 1.5, run
    assert run["lateral"] < 0.05 and abs(run["speed"] - 1.0) < 0.1, run
    assert row["truth"]["along_error"] <= 0.11 and row["truth"]["spread"] <= 0.2
    assert row["truth"]["vertical"] is None


def check_onboard(rows: list[dict[str, Any]], tmp: Path) -> None:
    [row] = rows
    assert row["drones"] == 2 and row["rounds"] >= 1 and row["violations"] == 0
    assert row["cpu_ms_per_round_per_drone"]["planner"] > 0
    assert row["cpu_ms_per_round_per_drone"]["process"] >= row["cpu_ms_per_round_per_drone"][
        "planner"]
    assert row["bytes_per_round_per_drone"] > 0 and row["exchange_cpu_us"] > 0


QUICK: dict[str, tuple[list[str], Callable[[list[dict[str, Any]], Path], None]]] = {
    "bench_planner": ([], check_planner),
    "bench_sim": ([], check_sim),
    "bench_scale": (["--plot", "{tmp}/scale.png"], check_scale),
    "bench_centralised": ([], check_centralised),
    "bench_zenoh": ([], check_zenoh),
    "bench_envelope": ([], check_envelope),
    "bench_console": ([], check_console),
    "fuzz_flight_area": ([], check_fuzz),
    "bench_streamer": ([], check_streamer),
    "bench_faults": ([], check_faults),
    "bench_braking": ([], check_braking),
    "bench_onboard": ([], check_onboard),
}


def test_every_benchmark_has_a_quick_run_here() -> None:
    assert sorted(p.stem for p in BENCHMARKS.glob("*.py")) == sorted(QUICK)


@pytest.mark.parametrize("name", sorted(QUICK))
def test_quick_mode_prints_every_documented_field(name: str, tmp_path: Path) -> None:
    missing, why = NEEDS.get(name, (False, ""))
    if missing:
        pytest.skip(why)
    extra, check = QUICK[name]
    args = [a.format(tmp=tmp_path) for a in extra]
    done = subprocess.run([sys.executable, str(BENCHMARKS / f"{name}.py"), "--quick", *args],
                          capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    rows = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    assert rows, f"{name} printed nothing\n{done.stderr[-3000:]}"
    documented = documented_fields(BENCHMARKS / f"{name}.py")
    for row in rows:
        got = flat(row)
        if list(row) == ["total"]:  # a last line of totals, listed under "Totals"
            got = flat(row["total"])
            expected = documented_fields(BENCHMARKS / f"{name}.py", "Totals")
        else:
            expected = documented
        assert got == expected, (f"undocumented: {sorted(got - expected)}, "
                                 f"missing: {sorted(expected - got)}")
    check(rows, tmp_path)
