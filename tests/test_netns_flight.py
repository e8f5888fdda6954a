"""Several hosts: the station, a zenoh router and the agents in network namespaces of their own,
10 % of the packets into one agents' namespace dropped (nftables) and 20 ms added each way on
its link (a userspace relay, tests/delay_relay.py), a scenario flown on the ideal plant: no
violation, every goal reached.

    station (this process, root namespace) 10.77.1.1 --- 10.77.1.2 router (sgzr)
    agents 0-2 (sgza) 10.77.2.2 ------------------------- 10.77.2.1 router
    agents 3-4 (sgzb) 10.77.3.2 --- 10 % input loss ----- 10.77.3.1:7448 relay, +20 ms
                                                                  -> router

Needs root, `ip` (iproute2) and `nft` (nftables); skipped with the reason otherwise. Every
namespace and process it makes is removed at the end.
"""

from __future__ import annotations

import subprocess
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from netns_links import built, in_ns, sh, spawn, veth, wait_port

from gcs.planning.zenoh_planner import ZenohFleet
from planner.mpc import fly_ideal
from planner.scenarios.scenario import load_scenario

ROOT = Path(__file__).resolve().parent.parent
SEED = ROOT / "config" / "scenarios" / "seed_custom.toml"
PORT = 7447
RELAY_PORT = 7448
DELAY = 0.02
"""[s] Added each way on the lossy link."""
PREFIX = "sgz"  # namespace and link names of this test
FLEET = "netns"

pytestmark = pytest.mark.timeout(240)


class Network:
    """The three namespaces and their links."""

    names = (f"{PREFIX}r", f"{PREFIX}a", f"{PREFIX}b")

    def __init__(self) -> None:
        self.made: list[str] = []

    def build(self) -> None:
        router, air_a, air_b = self.names
        for ns in self.names:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)  # an old run's
            sh("ip", "netns", "add", ns)
            self.made.append(ns)
            in_ns(ns, "ip", "link", "set", "lo", "up")
        self.link("", "10.77.1.1", router, "10.77.1.2", "0")
        self.link(air_a, "10.77.2.2", router, "10.77.2.1", "1")
        self.link(air_b, "10.77.3.2", router, "10.77.3.1", "2")
        # 10 % of what reaches agents 3-4 is lost (zenoh's TCP resends it, late)
        in_ns(air_b, "nft", "add", "table", "inet", "loss")
        in_ns(air_b, "nft", "add", "chain", "inet", "loss", "input",
              "{ type filter hook input priority 0 ; }")
        in_ns(air_b, "nft", "add", "rule", "inet", "loss", "input", "iifname", f"{PREFIX}2x",
              "numgen", "random", "mod", "10", "0", "counter", "drop")

    def link(self, ns_x: str, ip_x: str, ns_y: str, ip_y: str, tag: str) -> None:
        veth(PREFIX, ns_x, ip_x, ns_y, ip_y, tag)

    def dropped(self) -> int:
        out = subprocess.run(["ip", "netns", "exec", self.names[2], "nft", "list", "table",
                              "inet", "loss"], capture_output=True, text=True).stdout
        words = out.split()
        return int(words[words.index("packets") + 1]) if "packets" in words else 0

    def remove(self) -> None:
        subprocess.run(["ip", "link", "del", f"{PREFIX}0x"], capture_output=True)
        for ns in self.made:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self.made = []


@pytest.fixture
def network() -> Iterator[Network]:
    yield from built(Network())


def test_agents_in_namespaces_with_loss_on_one_link_fly_safely(
    network: Network, tmp_path: Path
) -> None:
    router, air_a, air_b = network.names
    # 16 s, not the seed's 10: in two fresh-clone suite runs here every round was cut at its
    # deadline (6-36 messages missing) and two drones ended 0.06-1.1 m short at 10 s, and in
    # one a drone 0.06 m short at 12 s (the lossy TCP link's retransmission backoff stalls
    # rounds); alone, 4 runs of 4 reach every goal by 10 s
    scenario = replace(load_scenario(SEED), duration=16.0)
    procs = [spawn(router, "router", "--listen", f"tcp/0.0.0.0:{PORT}", log=tmp_path / "r.log"),
             spawn(router, str(ROOT / "tests" / "delay_relay.py"), "10.77.3.1", str(RELAY_PORT),
                   "127.0.0.1", str(PORT), str(DELAY), log=tmp_path / "relay.log", module=False)]
    fleet = None
    try:
        wait_port(None, "10.77.1.2", PORT)  # the router listens
        wait_port(air_b, "10.77.3.1", RELAY_PORT)  # and the relay in front of it
        procs.append(spawn(air_a, "agent", "--fleet", FLEET, "--drones", "0-2", "--mode",
                           "client", "--connect", f"tcp/10.77.2.1:{PORT}",
                           log=tmp_path / "a.log"))
        procs.append(spawn(air_b, "agent", "--fleet", FLEET, "--drones", "3,4", "--mode",
                           "client", "--connect", f"tcp/10.77.3.1:{RELAY_PORT}",
                           log=tmp_path / "b.log"))
        fleet = ZenohFleet(scenario.planner, FLEET, budget=0.8, size=scenario.size,
                           zenoh_settings={"mode": "client",
                                           "connect/endpoints": [f"tcp/10.77.1.2:{PORT}"]})
        fleet.wait_for_agents(timeout=90.0)
        flight = fly_ideal(scenario, planner=fleet)
    finally:
        if fleet is not None:
            fleet.close_blocking()
        for p in procs:
            p.terminate()
        for p in procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(10)
    p = flight.positions
    gaps = np.linalg.norm(p[:, :, None, :] - p[:, None, :, :], axis=-1)
    gaps[:, np.arange(scenario.size), np.arange(scenario.size)] = np.inf
    assert gaps.min() >= scenario.planner.min_separation - 1e-6
    errors = np.linalg.norm(p[-1] - scenario.goals(), axis=1)
    assert (errors <= scenario.goal_tolerance).all(), errors
    assert network.dropped() > 0  # the loss really happened
    planned = [fp for fp in flight.fleet_plans if all(x is not None for x in fp.plans)]
    assert len(planned) >= len(flight.fleet_plans) // 2  # most rounds had every plan
