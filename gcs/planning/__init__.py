"""The station's planner back ends: what the station needs of a planner (`backends.Planner`)
and the planners it builds: in process (a thread or a worker process), agent processes on
this machine, or external agents over zenoh.

May import `gcs.config`, `gcs.ports`, `gcs.exceptions`, `planner` and `flightmath`; not the
flight loop, the vehicles or the results.
"""
