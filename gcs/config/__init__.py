"""The fleet file (`swarm-gcs serve FLEET.toml`): vehicles, MAVLink networks and URLs, and
the station's settings, read and checked before any vehicle is touched.

May import `gcs.exceptions`, `planner.scenarios` (the planner, graph and drone tables are the
scenario format's) and `flightmath`; nothing else of `gcs`.
"""
