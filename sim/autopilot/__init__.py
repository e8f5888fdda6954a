"""The simulated vehicle's PX4-like firmware: flight modes and their MAVLink encoding
(`modes`), arming, the offboard failsafe and auto modes (`firmware`), its own position
controller flown in HOLD, POSCTL, TAKEOFF, LAND and failsafe (`control`), and how it refuses
what a client asks (`rejections`).

May import `sim.physics`, `sim.params`, `sim.link` (the MAVLink dialect's constants) and
`sim.exceptions`; never the MAVLink endpoint (`sim.mavlink`) built on it.
"""
