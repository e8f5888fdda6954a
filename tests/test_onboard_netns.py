"""Onboard execution across hosts: the station, a zenoh router and each drone (its companion
and its simulated vehicle, linked by MAVLink on that host's loopback) in network namespaces of
their own; 10 % of the zenoh packets into drone 4's host dropped (nftables) and 20 ms added
each way on its link (tests/delay_relay.py); drone 3's zenoh link alone cut (nftables) for
`CUT`, as the fleet crosses: its companion hears no one, so it plans nothing and its vehicle
flies its committed plan to rest, then rejoins; the station's link blacked out for 5 s
mid-flight (nftables). No violation on the simulator's truth, every goal.

    station `serve` (sgos) 10.77.11.2 ---- 10.77.11.1 router (sgor)
    drone i (sgo<i>, i < 4) 10.77.2i.2 --- 10.77.2i.1 router
    drone 4 (sgo4)          10.77.24.2 --- 10.77.24.1:7448 relay, +20 ms; 10 % loss in sgo4
    this process            10.77.3i.1 --- 10.77.3i.2 sgo<i> (drone i's truth, UDP)

Needs root, `ip` and `nft`; skipped with the reason otherwise. Every namespace and process it
makes is removed at the end.
"""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from netns_links import built, in_ns, sh, spawn, veth, wait_port
from scipy.spatial.distance import pdist

from planner.scenarios.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SEED = ROOT / "config" / "scenarios" / "seed_custom.toml"
PREFIX = "sgo"
PORT, RELAY_PORT, MAVLINK_PORT = 7447, 7448, 14540
DELAY = 0.02
LOSSY, CUT_OFF = 4, 3
"""The drone behind the lossy, delayed link, and the drone whose zenoh link is cut."""
BLACKOUT = (3.0, 5.0)
"""Station time [s] the station's link goes dark, and for how long [s]."""
CUT = (2.5, 2.5)
"""Station time [s] drone `CUT_OFF`'s zenoh link is cut, and for how long [s]. At 2.5 s (1.5
s was tried first) the cut went unnoticed: the last reports drone 3 had heard were the
others' "not planned" ones, put between the warm-up and the first round (gcs.onboard.companion
`_report`), so it expected no one (14 runs with the cut at random in 0.5-5 s: 2 such)."""
DURATION = 20.0
"""[s] seed_custom's flight: the seed's 10 s, the time the slower rounds need, and room for a
stall of the lossy link: 10 % of a TCP link's packets dropped now and then drops a segment's
retransmissions too, and the backoff stalls the link for seconds (seen once in
tests/test_netns_flight.py: 36 messages missing a round for five rounds). At 16 s, one
fresh-clone suite run here left drone 4, behind the lossy link, 0.104 m from its goal."""
LIFT = 2.0
"""[m] The fleet file's frame has the ground at z = 0; seed_custom flies at z = 0, 1."""
M = 5

pytestmark = pytest.mark.timeout(300)


def drone_ns(i: int) -> str:
    return f"{PREFIX}{i}"


class Network:
    names = (f"{PREFIX}r", f"{PREFIX}s", *(drone_ns(i) for i in range(M)))

    def __init__(self) -> None:
        self.made: list[str] = []
        self.links: list[str] = []

    def build(self) -> None:
        router, station = self.names[:2]
        for ns in self.names:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)  # an old run's
            sh("ip", "netns", "add", ns)
            self.made.append(ns)
            in_ns(ns, "ip", "link", "set", "lo", "up")
        self.link(station, "10.77.11.2", router, "10.77.11.1", "s")
        for i in range(M):
            self.link(drone_ns(i), f"10.77.2{i}.2", router, f"10.77.2{i}.1", f"z{i}")
            self.link("", f"10.77.3{i}.1", drone_ns(i), f"10.77.3{i}.2", f"t{i}")
        lossy = drone_ns(LOSSY)
        in_ns(lossy, "nft", "add", "table", "inet", "loss")
        in_ns(lossy, "nft", "add", "chain", "inet", "loss", "input",
              "{ type filter hook input priority 0 ; }")
        in_ns(lossy, "nft", "add", "rule", "inet", "loss", "input", "iifname",
              f"{PREFIX}z{LOSSY}x", "numgen", "random", "mod", "10", "0", "counter", "drop")

    def link(self, ns_x: str, ip_x: str, ns_y: str, ip_y: str, tag: str) -> None:
        self.links.append(veth(PREFIX, ns_x, ip_x, ns_y, ip_y, tag))

    def dark(self, ns: str, device: str, table: str, on: bool) -> None:
        """Every packet into and out of `device` in `ns` dropped (on) or not."""
        if on:
            in_ns(ns, "nft", "add", "table", "inet", table)
            for hook in ("input", "output"):
                in_ns(ns, "nft", "add", "chain", "inet", table, hook,
                      f"{{ type filter hook {hook} priority 0 ; }}")
                in_ns(ns, "nft", "add", "rule", "inet", table, hook,
                      "oifname" if hook == "output" else "iifname", device, "drop")
        else:
            in_ns(ns, "nft", "delete", "table", "inet", table)

    def blackout(self, on: bool) -> None:
        """The station's link dark (on) or not."""
        self.dark(self.names[1], f"{PREFIX}sx", "dark", on)

    def cut(self, on: bool) -> None:
        """Drone `CUT_OFF`'s zenoh link dark (on) or not; its MAVLink is on its loopback."""
        self.dark(drone_ns(CUT_OFF), f"{PREFIX}z{CUT_OFF}x", "cut", on)

    def dropped(self) -> int:
        out = subprocess.run(["ip", "netns", "exec", drone_ns(LOSSY), "nft", "list", "table",
                              "inet", "loss"], capture_output=True, text=True).stdout
        words = out.split()
        return int(words[words.index("packets") + 1]) if "packets" in words else 0

    def remove(self) -> None:
        for x in self.links:
            subprocess.run(["ip", "link", "del", x], capture_output=True)
        for ns in self.made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self.made, self.links = [], []


@pytest.fixture
def network() -> Iterator[Network]:
    yield from built(Network())


class Fault:
    """`switch(True)` at `start` [s], `switch(False)` `length` [s] later, once each."""

    def __init__(self, switch: Callable[[bool], None], start: float, length: float) -> None:
        self.switch, self.start, self.end = switch, start, start + length
        self.state = "before"

    def at(self, t: float) -> None:
        if self.state == "before" and t >= self.start:
            self.switch(True)
            self.state = "on"
        elif self.state == "on" and t >= self.end:
            self.switch(False)
            self.state = "after"


class Truth(asyncio.DatagramProtocol):
    """The vehicles' truth datagrams (tests/ns_vehicle.py), as they come."""

    def __init__(self) -> None:
        self.rows: list[tuple[int, float, np.ndarray, str]] = []
        self.latest: dict[int, tuple[np.ndarray, str]] = {}

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        drone, t, n, e, d, mode = json.loads(data)
        p = np.array([n, e, -d])  # NED to the fleet frame's z up
        self.rows.append((drone, t, p, mode))
        self.latest[drone] = (p, mode)

    def modes(self) -> list[str]:
        return [self.latest.get(i, (None, ""))[1] for i in range(M)]

    def gaps(self, t0: float, t1: float) -> np.ndarray:
        """Pairwise distances (K, M(M-1)/2) [m] on a 50 Hz grid over [t0, t1] (unix [s]),
        each vehicle's truth interpolated to it."""
        grid = np.arange(t0, t1, 0.02)
        at = []
        for i in range(M):
            rows = [(t, p) for d, t, p, _ in self.rows if d == i]
            ts = np.array([t for t, _ in rows])
            ps = np.array([p for _, p in rows])
            assert len(ts) > 0.9 * (t1 - t0) / 0.02, (i, len(ts))  # no truth went missing
            at.append(np.column_stack([np.interp(grid, ts, ps[:, c]) for c in range(3)]))
        positions = np.stack(at, axis=1)
        return np.array([pdist(p) for p in positions])


def fleet_file(tmp: Path) -> tuple[Path, np.ndarray, np.ndarray]:
    """seed_custom as a fleet file, lifted `LIFT` m; its starts and goals there [m]."""
    scenario = load_scenario(SEED)
    starts, goals = scenario.starts() + [0, 0, LIFT], scenario.goals() + [0, 0, LIFT]
    cfg = scenario.planner
    lines = [
        'name = "netonb"', f"duration = {DURATION}",
        "[station]", 'execution = "onboard"', "zenoh = false", 'streamer = "inprocess"',
        "shared_mavsdk = false", f'zenoh_connect = "tcp/10.77.11.1:{PORT}"',
        "[planner]", f"horizon = {cfg.horizon}", f"dt = {cfg.dt}",
        f"replan_period = {cfg.replan_period}", f"min_separation = {cfg.min_separation}",
        f"max_acc = {cfg.max_acc}", f"rho = {cfg.rho}", f"max_iterations = {cfg.max_iterations}",
        f"q_position = {cfg.q_position}", f"q_velocity = {cfg.q_velocity}",
        f"r_acceleration = {cfg.r_acceleration}",
    ]
    for i, (start, goal) in enumerate(zip(starts, goals)):  # each on a host of its own
        lines += ["[[vehicles]]", f'url = "udpin://0.0.0.0:{MAVLINK_PORT + i}"',
                  "system_id = 1", f"start = {json.dumps(start.tolist())}",
                  f"goal = {json.dumps(goal.tolist())}"]
    path = tmp / "fleet.toml"
    path.write_text("\n".join(lines) + "\n")
    return path, starts, goals


async def test_companions_in_namespaces_with_loss_and_a_station_blackout_fly_safely(
    network: Network, tmp_path: Path
) -> None:
    router, station = network.names[:2]
    path, starts, goals = fleet_file(tmp_path)
    loop = asyncio.get_running_loop()
    transport, truth = await loop.create_datagram_endpoint(Truth, ("0.0.0.0", 0))
    truth_port = transport.get_extra_info("sockname")[1]
    procs = [spawn(router, "router", "--listen", f"tcp/0.0.0.0:{PORT}", log=tmp_path / "r.log"),
             spawn(router, str(ROOT / "tests" / "delay_relay.py"), f"10.77.2{LOSSY}.1",
                   str(RELAY_PORT), "127.0.0.1", str(PORT), str(DELAY),
                   log=tmp_path / "relay.log", module=False)]
    try:
        wait_port(station, "10.77.11.1", PORT)
        wait_port(drone_ns(LOSSY), f"10.77.2{LOSSY}.1", RELAY_PORT)
        for i in range(M):
            north, east, up = (float(c) for c in starts[i])
            procs.append(spawn(drone_ns(i), str(ROOT / "tests" / "ns_vehicle.py"), str(i),
                               str(north), str(east), str(-up), str(MAVLINK_PORT + i),
                               f"10.77.3{i}.1", str(truth_port),
                               log=tmp_path / f"vehicle{i}.log", module=False))
        for i in range(M):
            endpoint = (f"tcp/10.77.2{i}.1:{RELAY_PORT}" if i == LOSSY
                        else f"tcp/10.77.2{i}.1:{PORT}")
            procs.append(spawn(drone_ns(i), "onboard", str(path), "--drone", str(i), "--mode",
                               "client", "--connect", endpoint,
                               log=tmp_path / f"companion{i}.log"))
        serve = spawn(station, "serve", str(path), log=tmp_path / "serve.log")
        procs.append(serve)
        for _ in range(1200):  # bounded: every vehicle flown by its companion, at most 120 s
            if truth.modes() == ["OFFBOARD"] * M:
                break
            await asyncio.sleep(0.1)
        assert truth.modes() == ["OFFBOARD"] * M, truth.modes()
        flying, start = time.monotonic(), time.time()
        faults = [Fault(network.blackout, *BLACKOUT), Fault(network.cut, *CUT)]
        for _ in range(int((DURATION + 20.0) / 0.02)):  # bounded: until serve is done
            t = time.monotonic() - flying
            for fault in faults:
                fault.at(t)
            if serve.poll() is not None:
                break
            await asyncio.sleep(0.02)
        assert serve.returncode == 0, (tmp_path / "serve.log").read_text()[-2000:]
        await asyncio.sleep(0.2)  # the last truth in
        end = time.time()
        final = np.array([truth.latest[i][0] for i in range(M)])
        modes = truth.modes()
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)
        transport.close()
    with open(tmp_path / "truth.csv", "w") as f:  # to look at where it fails
        f.write("drone,unix_t,x,y,z,mode\n")
        for drone, t, p, mode in truth.rows:
            f.write(f"{drone},{t:.4f},{p[0]:.4f},{p[1]:.4f},{p[2]:.4f},{mode}\n")
    gaps = truth.gaps(start, end)
    k, pair = np.unravel_index(gaps.argmin(), gaps.shape)
    isolated = [re.findall(r"(\d+) rounds isolated", (tmp_path / f"companion{i}.log")
                           .read_text()) for i in range(M)]
    print(f"hosts of their own: truth min separation {gaps.min():.3f} m, goal errors "
          f"{np.round(np.linalg.norm(final - goals, axis=1), 3).tolist()} m, "
          f"{network.dropped()} zenoh packets dropped into drone {LOSSY}'s host, rounds "
          f"isolated {isolated}")
    assert gaps.min() >= 0.4, (f"{gaps.min():.3f} m, pair {pair} of pdist's order, "
                               f"{0.02 * k:.2f} s into the flight")
    errors = np.linalg.norm(final - goals, axis=1)
    assert (errors <= 0.1).all(), errors
    assert modes == ["HOLD"] * M  # the station's hold order at the end
    assert network.dropped() > 0
    # drone 3's companion planned nothing through its cut (the others may too, for a round
    # whose reports are all late on a loaded CPU: that costs progress, not separation)
    log = (tmp_path / f"companion{CUT_OFF}.log").read_text()
    assert "heard none of the other companions" in log, log[-2000:]
    # and the others, on links that work, heard each other through it: a round of them all
    # without a report came as the cut ended, when their messages to drone 3 blocked (a
    # reliable, blocking put fills the router's queue to a dark link, and it then holds up
    # everything it forwards: 4 flights in 5)
    assert sum(int(n[0]) for n in isolated[:3]) <= 1, isolated
    # the clocks compared through the reports (gcs.onboard.clock_offsets): one clock here,
    # so the least delay is the link's, DELAY (plus ~2 ms) to and from the lossy drone only
    for i in range(M):
        text = (tmp_path / f"companion{i}.log").read_text()
        [seen] = re.findall(r"least delay (\{[^}]*\}) ms", text)
        delays = {int(j): float(d) for j, d in re.findall(r"(\d+): ([-\d.]+)", seen)}
        assert set(delays) == set(range(M)) - {i}, (i, delays)
        for j, d in delays.items():
            slow = LOSSY in (i, j)
            assert 1e3 * DELAY <= d < 1e3 * DELAY + 10 if slow else 0 <= d < 10, (i, delays)
