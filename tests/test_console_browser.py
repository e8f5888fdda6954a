"""The operator console in a real headless Chromium (Debian's, driven by playwright) on one
`swarm-gcs sim config/scenarios/seed_custom.toml --console 127.0.0.1:0` flight shared by the
checks, in order: five vehicles are drawn where the snapshot says and move; the min-separation
figure is the one of the snapshot the station sent the page (on its stream), and never more
than /api/state's a moment later; no token, no answer (401); "Hold all" puts every simulated
vehicle in HOLD within 1 s (on the simulator's truth), "Resume" flies them on, a click on the
map sends a vehicle to a new goal, a row's "land" lands that vehicle (truth again); then
`swarm-gcs view` replays the run and its slider shows trajectories.csv's positions.

Skipped, with the reason, where playwright or /usr/bin/chromium is missing (`.ci/run` installs
Debian's chromium as root; playwright's own browser download needs the internet). The page's
screenshot is written to the run directory, and to $SWARM_GCS_SCREENSHOT when set (the
README's docs/console.png is one).
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "config" / "scenarios" / "seed_custom.toml"
CHROMIUM = Path("/usr/bin/chromium")
FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip
VIEWPORT = {"width": 1480, "height": 1000}
DURATION = 18.0
"""[s] seed_custom's 10 s flight, lengthened so that the checks fit on a busy 2-core machine."""
START_TIMEOUT = 60.0
"""[s] For the sim to print the console's URL and start flying (MAVSDK, planner warm-up)."""

try:
    from playwright.sync_api import Page, sync_playwright
except ImportError:  # pragma: no cover - the dev extras install it
    sync_playwright = None  # type: ignore[assignment]

pytestmark = [
    pytest.mark.skipif(
        sync_playwright is None, reason="playwright is not installed (pip install -e '.[dev]')"
    ),
    pytest.mark.skipif(
        not CHROMIUM.exists(),
        reason=f"no browser: {CHROMIUM} is missing (Debian: apt-get install -y chromium, "
        "as .ci/run does as root)",
    ),
]


def drawn_vehicles(page: Page) -> dict[int, tuple[float, float, float]]:
    """The vehicles the top view shows: id -> the fleet-frame position it was drawn from."""
    marks = page.eval_on_selector_all(
        "#top .vehicle", "gs => gs.map(g => [+g.dataset.id, +g.dataset.x, +g.dataset.y,"
        " +g.dataset.z, g.getAttribute('visibility')])",
    )
    return {int(m[0]): (m[1], m[2], m[3]) for m in marks if m[4] == "visible"}


def swarm_gcs() -> list[str]:
    script = Path(sys.executable).with_name("swarm-gcs")
    return [str(script)] if script.exists() else [sys.executable, "-m", "gcs.cli"]


class Output:
    """A child's stdout and stderr, read by a thread (the console's URL is printed there)."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        assert proc.stdout is not None
        self._thread = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._thread.start()

    def _read(self, stream: Any) -> None:
        for line in stream:
            self.lines.append(line)

    def url(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(self.lines):
                found = re.search(r"^console: (http://\S+)", line)
                if found:
                    return found.group(1)
            time.sleep(0.05)
        raise AssertionError("no console URL printed:\n" + "".join(self.lines[-40:]))


@dataclass
class Flight:
    proc: subprocess.Popen[str]
    output: Output
    url: str
    out: Path
    page: Page
    context: Any
    stream: Any  # the page's WebSocket (playwright's), on which the station sends snapshots
    marks: dict[str, Any] = field(default_factory=dict)  # what the checks did, and when

    @property
    def base(self) -> str:
        return self.url.split("/?")[0]

    @property
    def token(self) -> str:
        return self.url.split("token=")[1]

    def api(self, path: str, token: str | None = "", data: bytes | None = None) -> tuple[int, Any]:
        headers = {"Content-Type": "application/json"} if data is not None else {}
        if token is not None:
            headers["Authorization"] = f"Bearer {token or self.token}"
        request = urllib.request.Request(self.base + path, data=data, headers=headers)
        try:
            with urllib.request.urlopen(request, timeout=5) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"null")

    def station_time(self) -> float:
        t = self.page.evaluate("document.body.dataset.t")
        return float(t) if t else -1.0

    def wait_time(self, t: float, timeout: float = START_TIMEOUT) -> None:
        deadline = time.monotonic() + timeout
        while self.station_time() < t:
            assert time.monotonic() < deadline, f"the page never showed station time {t} s"
            assert self.proc.poll() is None, "".join(self.output.lines[-40:])
            time.sleep(0.05)

    def vehicles(self) -> dict[int, tuple[float, float, float]]:
        return drawn_vehicles(self.page)

    def row_states(self) -> list[str]:
        return self.page.eval_on_selector_all(
            "#vehicles tbody tr", "rows => rows.map(r => r.dataset.state)"
        )


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Flight]:
    out = tmp_path_factory.mktemp("console-flight")
    proc = subprocess.Popen(
        [*swarm_gcs(), "sim", str(SCENARIO), "--console", "127.0.0.1:0", "--no-live",
         "--out", str(out / "run"), "--set", f"duration={DURATION}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
    )  # fmt: skip
    output = Output(proc)
    try:
        url = output.url(START_TIMEOUT)
        assert sync_playwright is not None
        with sync_playwright() as pw:
            context = pw.chromium.launch_persistent_context(
                str(out / "profile"), executable_path=str(CHROMIUM), args=FLAGS,
                headless=True, viewport=VIEWPORT,
            )  # fmt: skip
            try:
                page = context.new_page()
                with page.expect_websocket(lambda ws: "/api/stream" in ws.url) as stream:
                    page.goto(url)
                yield Flight(proc, output, url, out / "run", page, context, stream.value)
            finally:
                context.close()
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def test_five_vehicles_are_drawn_where_the_snapshot_says_and_move(flight: Flight) -> None:
    flight.wait_time(0.0)
    page = flight.page
    first = flight.vehicles()
    assert sorted(first) == [0, 1, 2, 3, 4]
    # each marker is drawn at its fleet-frame position (north up, east right); read at once,
    # the page redraws every 0.1 s
    offsets = page.eval_on_selector_all("#top .vehicle", """gs => gs.map(g => {
        const r = g.querySelector('.body').getBoundingClientRect();
        const c = swarmConsole.clientPoint(+g.dataset.x, +g.dataset.y);
        return [r.x + r.width / 2 - c.x, r.y + r.height / 2 - c.y]; })""")
    assert len(offsets) == 5 and np.all(np.abs(offsets) < 1.0), offsets
    # and they move: each one's drawn position goes at least 5 cm from where it was at the
    # start (some wait for the others in the crowd for seconds: bounded by 8 s)
    farthest = dict.fromkeys(first, 0.0)
    deadline = time.monotonic() + 8.0
    while min(farthest.values()) < 0.05 and time.monotonic() < deadline:
        time.sleep(0.1)
        for i, p in flight.vehicles().items():
            farthest[i] = max(farthest[i], float(np.linalg.norm(np.subtract(p, first[i]))))
    assert min(farthest.values()) >= 0.05, farthest
    assert page.locator("#top .layer-plan polyline[points]").count() == 5
    assert flight.row_states() == ["offboard"] * 5


def test_the_min_separation_figure_is_the_one_of_the_snapshot_sent(flight: Flight) -> None:
    """The figure drawn is the one of the snapshot the station sent the page (its own stream,
    seen by playwright); and /api/state a moment later never says more (the figure only
    shrinks)."""
    page = flight.page
    matched = 0
    for _ in range(20):
        with flight.stream.expect_event("framereceived") as frame:
            pass  # the station's next snapshot
        state = json.loads(frame.value)
        deadline = time.monotonic() + 1.0
        while (seq := page.evaluate("+document.body.dataset.seq")) < state["seq"]:
            assert time.monotonic() < deadline, "the page did not draw the snapshot it got"
            time.sleep(0.01)
        value, text = page.evaluate(
            "[document.getElementById('fig-min_separation').dataset.value,"
            " document.getElementById('fig-min_separation').textContent]"
        )
        assert text.startswith(f"{float(value):.3f} m (required 0.400)")
        if seq == state["seq"]:  # else it drew the next one already: try again
            assert float(value) == state["figures"]["min_separation"]
            matched += 1
        status, now = flight.api("/api/state")
        assert status == 200 and now["figures"]["min_separation"] <= float(value)
        if matched >= 3:
            break
    assert matched >= 3, "the page never showed the snapshot it had just been given"


def test_a_request_without_the_token_gets_401(flight: Flight) -> None:
    for path in ("/", "/api/state", "/api/trail"):
        assert flight.api(path, token=None)[0] == 401
        assert flight.api(path, token="wrong" + flight.token[5:])[0] == 401
    hold = json.dumps({"command": "hold", "vehicles": "all"}).encode()
    assert flight.api("/api/command", token=None, data=hold)[0] == 401
    time.sleep(0.3)
    assert flight.row_states() == ["offboard"] * 5
    flight.wait_time(4.0)  # trails and plans to show
    flight.page.screenshot(path=str(flight.out.parent / "console.png"))
    target = os.environ.get("SWARM_GCS_SCREENSHOT")
    if target:
        shutil.copy(flight.out.parent / "console.png", target)


def test_hold_all_then_resume_from_the_page(flight: Flight) -> None:
    page = flight.page
    flight.marks["hold"] = flight.station_time()  # the click comes after this
    with page.expect_response("**/api/command") as answer:
        page.click("#hold-all")
    body = answer.value.json()
    assert [o["ok"] for o in body["outcomes"]] == [True] * 5, body
    deadline = time.monotonic() + 1.0  # the page says so within 1 s too
    while flight.row_states() != ["hold"] * 5:
        assert time.monotonic() < deadline, flight.row_states()
        time.sleep(0.02)
    time.sleep(1.5)  # they brake to a stop in HOLD
    deadline = time.monotonic() + 5
    while flight.row_states() != ["offboard"] * 5:
        assert time.monotonic() < deadline, flight.row_states()
        with page.expect_response("**/api/command"):
            page.click("#resume-all")  # refused for a vehicle still moving; it says so
        time.sleep(0.4)
    flight.marks["resumed"] = flight.station_time()


def test_a_click_on_the_map_sends_a_vehicle_to_a_new_goal(flight: Flight) -> None:
    page = flight.page
    page.click('#vehicles tbody tr[data-id="2"] td.c-state')
    page.fill("#goal-z", "0.5")
    page.click("#set-goal")
    goal = (0.3, 1.5)  # x north, y east [m]
    c = page.evaluate(f"swarmConsole.clientPoint({goal[0]}, {goal[1]})")
    with page.expect_response("**/api/goal") as answer:
        page.mouse.click(c["x"], c["y"])
    [outcome] = answer.value.json()["outcomes"]
    assert outcome["ok"], outcome
    deadline = time.monotonic() + 2.0  # the next snapshot has it (the latest may be older)
    while (sent := flight.api("/api/state")[1]["vehicles"][2]["goal"])[2] != 0.5:
        assert time.monotonic() < deadline, sent
        time.sleep(0.05)
    assert abs(sent[0] - goal[0]) < 0.01 and abs(sent[1] - goal[1]) < 0.01 and sent[2] == 0.5
    flight.marks["goal"] = sent
    with page.expect_response("**/api/command") as answer:
        page.click('#vehicles tbody tr[data-id="4"] button[data-command="land"]')
    assert answer.value.json()["outcomes"] == [{"vehicle": 4, "ok": True, "detail": "landing"}]
    flight.marks["land"] = flight.station_time()


def truth_modes(path: Path, offset: float) -> dict[int, list[tuple[float, str]]]:
    """Each vehicle's (station time [s], mode) rows of the simulator's truth."""
    modes: dict[int, list[tuple[float, str]]] = {}
    with path.open(newline="") as f:
        for row in csv.DictReader(f):
            t = float(row["t"]) - offset
            modes.setdefault(int(row["sysid"]) - 1, []).append((t, row["mode"]))
    return modes


def first(rows: list[tuple[float, str]], mode: str, after: float) -> float | None:
    return next((t for t, m in rows if t >= after and m == mode), None)


def test_the_simulator_truth_saw_the_commands(flight: Flight) -> None:
    assert {"hold", "resumed", "goal", "land"} <= set(flight.marks), "earlier checks failed"
    assert flight.proc.wait(90) == 0, "".join(flight.output.lines[-40:])
    summary = json.loads((flight.out / "summary.json").read_text())
    modes = truth_modes(flight.out / "truth.csv", summary["sim_offset_s"])
    t_hold = flight.marks["hold"]
    for i in range(5):
        held = first(modes[i], "HOLD", t_hold)
        assert held is not None and held - t_hold <= 1.0, (i, held, t_hold)
        assert all(m == "OFFBOARD" for t, m in modes[i] if 0 <= t < t_hold)
        back = first(modes[i], "OFFBOARD", held)
        assert back is not None and back <= flight.marks["resumed"] + 0.5, (i, back)
    landed = first(modes[4], "LAND", flight.marks["land"] - 0.5)
    assert landed is not None and landed <= flight.marks["land"] + 1.0
    assert np.allclose(summary["goals"][2], flight.marks["goal"])
    commands = [c[1] for c in summary["operator_commands"]]
    assert commands.count("hold") == 5 and "goal" in commands and "land" in commands


def test_view_replays_the_run_with_the_positions_of_trajectories_csv(flight: Flight) -> None:
    flight.proc.wait(90)  # the run directory is complete
    rows = np.loadtxt(flight.out / "trajectories.csv", delimiter=",", skiprows=1)
    proc = subprocess.Popen(
        [*swarm_gcs(), "view", str(flight.out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT,
    )  # fmt: skip
    output = Output(proc)
    try:
        page = flight.context.new_page()
        page.goto(output.url(30))
        page.wait_for_selector("body[data-ready=true]", timeout=10000)
        slider = page.locator("#slider")
        last = int(slider.get_attribute("max") or 0)
        assert last > 50  # 10 s at the replay's 10 Hz
        for k in (0, last // 3, last // 2, last):
            slider.fill(str(k))
            t = float(slider.get_attribute("data-t") or "nan")
            at = rows[np.isclose(rows[:, 0], t, atol=5e-4)]
            assert len(at) == 5, (k, t)
            drawn = drawn_vehicles(page)
            for drone, x, y, z in at[:, 1:5]:
                assert np.allclose(drawn[int(drone)], (x, y, z), atol=1.5e-3), (k, t, drone)
        page.close()
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(20) == 0


