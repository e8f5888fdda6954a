"""The vehicle side of the station: what the station needs of one vehicle
(`session.VehicleSession`), its MAVSDK implementation (`link`), shared MAVSDK instances, and
per-autopilot adapters (`autopilots/`: PX4, ArduPilot).

May import `gcs.estimation`, `gcs.config`, `gcs.exceptions` and `flightmath`; not the flight
loop, the planner back ends or `planner`.
"""
