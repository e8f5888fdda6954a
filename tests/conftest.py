"""pytest set-up for every test: MAVLink 2 framing in pymavlink.

pymavlink picks its wire version from MAVLINK20 when `pymavlink.mavutil` is first imported; a
conftest is imported before any test module, so every test (and the helpers in
`conftest_sim.py`) sees MAVLink 2, whatever it imports first.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"
