"""The fleet file (`swarm-gcs serve FLEET.toml`, `fleet`): its vehicles and MAVLink networks as
validated (`vehicles`), MAVLink URLs (`mavlink_urls`), and the station's settings (`station`),
read by planner.scenarios.reader and checked before any vehicle is touched.

May import `gcs.exceptions`, `planner` (the planner, graph and drone tables are the scenario
format's) and `flightmath`; nothing else of `gcs`.
"""
