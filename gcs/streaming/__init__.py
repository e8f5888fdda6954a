"""The setpoint stream a stalled station cannot stop: the plan book (committed plans, staged
plans, holds), the setpoint maths, the streamer loop with its watchdog, the telemetry board the
station reads, and where it all runs (`host.LocalStreams` in the station's loop,
`process.StreamerProcess` in a process of its own that owns the vehicle links).

May import `gcs.vehicles`, `gcs.estimation`, `gcs.config`, `gcs.exceptions`, `planner.protocol`
and `flightmath`; never `gcs.station` (which drives it), `gcs.results`, `gcs.simflight` or
`gcs.cli`.
"""
