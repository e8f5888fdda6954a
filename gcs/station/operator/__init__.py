"""What the operator sees of the station and says to it: the one published snapshot of the
station (`snapshot`, built by `publisher`), the operator's commands (`commands`: hold, land,
resume, a new goal) and goal changes over zenoh for `serve` (`goals`).

Part of `gcs.station`: may import what the station may (`gcs.planning`, `gcs.vehicles` and
below, `planner`, `flightmath`).
"""
