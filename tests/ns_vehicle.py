"""One simulated vehicle in a process of its own (run in a drone's network namespace by
tests/test_onboard_netns.py), sending its MAVLink to 127.0.0.1:PORT there and its truth to
the test over UDP.

    python tests/ns_vehicle.py DRONE NORTH EAST DOWN PORT TRUTH_HOST TRUTH_PORT

Every `PERIOD` s one datagram of JSON [drone, unix time [s], north, east, down [m], mode] goes
to TRUTH_HOST:TRUTH_PORT. Runs until SIGTERM.
"""

from __future__ import annotations

import asyncio
import json
import signal
import socket
import sys
import time

from sim.fleet import SimFleet, Spawn

PERIOD = 0.02
"""[s] Between two truth datagrams."""


async def main(drone: int, ned: tuple[float, float, float], port: int,
               truth: tuple[str, int]) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    loop.add_signal_handler(signal.SIGTERM, stop.set)
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    async with SimFleet([Spawn(ned)], host="127.0.0.1", base_port=port) as fleet:
        while not stop.is_set():
            state = fleet.truth(0)
            n, e, d = state.position_ned
            out.sendto(json.dumps([drone, time.time(), n, e, d, state.mode]).encode(), truth)
            try:
                await asyncio.wait_for(stop.wait(), PERIOD)
            except TimeoutError:
                pass
    out.close()


if __name__ == "__main__":
    drone, n, e, d, port, host, truth_port = sys.argv[1:8]
    asyncio.run(main(int(drone), (float(n), float(e), float(d)), int(port),
                     (host, int(truth_port))))
