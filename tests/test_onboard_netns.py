"""Onboard execution across hosts: the station, a zenoh router and the companions in network
namespaces of their own; 10 % of the zenoh packets into one companions' namespace dropped
(nftables) and 20 ms added each way on its link (tests/delay_relay.py); the station's link
blacked out for 5 s mid-flight (nftables). No violation on the simulator's truth, every goal.

    station `serve` (sgos) 10.77.11.2 ---- 10.77.11.1 router (sgor)
    companions 0-2 (sgoa) 10.77.12.2 ----- 10.77.12.1 router
    companions 3-4 (sgob) 10.77.13.2 ----- 10.77.13.1:7448 relay, +20 ms, 10 % loss in
    vehicles 0-2 (this process) 10.77.22.1 -- 10.77.22.2 sgoa    (MAVLink, each companion's
    vehicles 3-4 (this process) 10.77.23.1 -- 10.77.23.2 sgob     own port)

Needs root, `ip` and `nft`; skipped with the reason otherwise. Every namespace and process it
makes is removed at the end.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import time
from collections.abc import Iterator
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
BLACKOUT = (3.0, 5.0)
"""Station time [s] the station's link goes dark, and for how long [s]."""
DURATION = 20.0
"""[s] seed_custom's flight: the seed's 10 s, the time the slower rounds need, and room for a
stall of the lossy link: 10 % of a TCP link's packets dropped now and then drops a segment's
retransmissions too, and the backoff stalls the link for seconds (seen once in
tests/test_netns_flight.py: 36 messages missing a round for five rounds). At 16 s, one
fresh-clone suite run here left drone 4, behind the lossy link, 0.104 m from its goal."""
LIFT = 2.0
"""[m] The fleet file's frame has the ground at z = 0; seed_custom flies at z = 0, 1."""

pytestmark = pytest.mark.timeout(300)


class Network:
    names = (f"{PREFIX}r", f"{PREFIX}s", f"{PREFIX}a", f"{PREFIX}b")

    def __init__(self) -> None:
        self.made: list[str] = []
        self.links: list[str] = []

    def build(self) -> None:
        router, station, air_a, air_b = self.names
        for ns in self.names:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)  # an old run's
            sh("ip", "netns", "add", ns)
            self.made.append(ns)
            in_ns(ns, "ip", "link", "set", "lo", "up")
        self.link(station, "10.77.11.2", router, "10.77.11.1", "1")
        self.link(air_a, "10.77.12.2", router, "10.77.12.1", "2")
        self.link(air_b, "10.77.13.2", router, "10.77.13.1", "3")
        self.link("", "10.77.22.1", air_a, "10.77.22.2", "4")
        self.link("", "10.77.23.1", air_b, "10.77.23.2", "5")
        in_ns(air_b, "nft", "add", "table", "inet", "loss")
        in_ns(air_b, "nft", "add", "chain", "inet", "loss", "input",
              "{ type filter hook input priority 0 ; }")
        in_ns(air_b, "nft", "add", "rule", "inet", "loss", "input", "iifname", f"{PREFIX}3x",
              "numgen", "random", "mod", "10", "0", "counter", "drop")

    def link(self, ns_x: str, ip_x: str, ns_y: str, ip_y: str, tag: str) -> None:
        self.links.append(veth(PREFIX, ns_x, ip_x, ns_y, ip_y, tag))

    def blackout(self, on: bool) -> None:
        """Every packet into and out of the station's namespace dropped (on) or not."""
        station = self.names[1]
        if on:
            in_ns(station, "nft", "add", "table", "inet", "dark")
            for hook in ("input", "output"):
                in_ns(station, "nft", "add", "chain", "inet", "dark", hook,
                      f"{{ type filter hook {hook} priority 0 ; }}")
                in_ns(station, "nft", "add", "rule", "inet", "dark", hook,
                      "oifname" if hook == "output" else "iifname", f"{PREFIX}1x", "drop")
        else:
            in_ns(station, "nft", "delete", "table", "inet", "dark")

    def dropped(self) -> int:
        out = subprocess.run(["ip", "netns", "exec", self.names[3], "nft", "list", "table",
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
    for i, (start, goal) in enumerate(zip(starts, goals)):
        lines += ["[[vehicles]]", f'url = "udpin://0.0.0.0:{MAVLINK_PORT + i}"',
                  f"system_id = {i % 3 + 1}", f"start = {json.dumps(start.tolist())}",
                  f"goal = {json.dumps(goal.tolist())}"]
    path = tmp / "fleet.toml"
    path.write_text("\n".join(lines) + "\n")
    return path, starts, goals


async def test_companions_in_namespaces_with_loss_and_a_station_blackout_fly_safely(
    network: Network, tmp_path: Path
) -> None:
    from sim.fleet import SimFleet, Spawn

    router, station, air_a, air_b = network.names
    path, starts, goals = fleet_file(tmp_path)
    procs = [spawn(router, "router", "--listen", f"tcp/0.0.0.0:{PORT}", log=tmp_path / "r.log"),
             spawn(router, str(ROOT / "tests" / "delay_relay.py"), "10.77.13.1", str(RELAY_PORT),
                   "127.0.0.1", str(PORT), str(DELAY), log=tmp_path / "relay.log", module=False)]
    groups = [(air_a, "10.77.22.2", [0, 1, 2], f"tcp/10.77.12.1:{PORT}"),
              (air_b, "10.77.23.2", [3, 4], f"tcp/10.77.13.1:{RELAY_PORT}")]
    fleets = []
    samples: list[np.ndarray] = []
    try:
        wait_port(station, "10.77.11.1", PORT)
        wait_port(air_b, "10.77.13.1", RELAY_PORT)
        for _, host, drones, _ in groups:
            spawns = [Spawn((float(starts[i][0]), float(starts[i][1]), -float(starts[i][2])))
                      for i in drones]
            fleet = SimFleet(spawns, host=host, base_port=MAVLINK_PORT + drones[0],
                             bind_host="0.0.0.0")
            await fleet.start()
            fleets.append((fleet, drones))
        for ns, _, drones, endpoint in groups:
            for i in drones:
                procs.append(spawn(ns, "onboard", str(path), "--drone", str(i), "--mode",
                                   "client", "--connect", endpoint,
                                   log=tmp_path / f"companion{i}.log"))
        serve = spawn(station, "serve", str(path), log=tmp_path / "serve.log")
        procs.append(serve)

        def truth() -> tuple[np.ndarray, list[str]]:
            p, modes = np.zeros((5, 3)), [""] * 5
            for fleet, drones in fleets:
                for k, i in enumerate(drones):
                    t = fleet.truth(k)
                    p[i], modes[i] = np.asarray(t.position_ned) * [1, 1, -1], t.mode
            return p, modes

        for _ in range(1200):  # bounded: every vehicle flown by its companion, at most 120 s
            if all(m == "OFFBOARD" for m in truth()[1]):
                break
            await asyncio.sleep(0.1)
        assert all(m == "OFFBOARD" for m in truth()[1]), truth()[1]
        flying = time.monotonic()
        dark = False
        for _ in range(int((DURATION + 20.0) / 0.02)):  # bounded: until serve is done
            p, _ = truth()
            samples.append(p)
            t = time.monotonic() - flying
            if not dark and t >= BLACKOUT[0]:
                network.blackout(True)
                dark = True
            elif dark and t >= BLACKOUT[0] + BLACKOUT[1]:
                network.blackout(False)
                dark = None  # type: ignore[assignment]
            if serve.poll() is not None:
                break
            await asyncio.sleep(0.02)
        assert serve.returncode == 0, (tmp_path / "serve.log").read_text()[-2000:]
        final, modes = truth()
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
        for fleet, _ in fleets:
            await fleet.stop()
    gaps = np.array([pdist(s) for s in samples])
    k, pair = np.unravel_index(gaps.argmin(), gaps.shape)
    assert gaps.min() >= 0.4, (f"{gaps.min():.3f} m, pair {pair} of pdist's order, "
                               f"sample {k} of {len(samples)} (50 Hz from the start)")
    errors = np.linalg.norm(final - goals, axis=1)
    assert (errors <= 0.1).all(), errors
    assert modes == ["HOLD"] * 5  # the station's hold order at the end
    assert network.dropped() > 0
