"""The flight loop: the ground station (`ground_station.GroundStation`) with its fleet state,
health checks, replan loop and deadline rule, warm-up, setpoints and 50 Hz setpoint streams,
the loop watchdog, the station's log, the start-of-flight area check, and what the operator
sees and says (`operator`: the published snapshot, commands, goal changes over zenoh).

May import `gcs.planning`, `gcs.vehicles` (through their Protocols and factories),
`gcs.estimation`, `gcs.config`, `planner` and `flightmath`; never `gcs.results`,
`gcs.simflight` or `gcs.cli`.
"""
