"""Sim in the loop: a scenario flown in the simulator by the ground station (`swarm-gcs sim`).

The one place that knows both the simulator (`sim`) and the station: it composes them through
their public constructors, scripts events (a vehicle killed, a goal changed) and reads the
results from the simulator's truth. May import `gcs.results`, `gcs.station` and below, `sim`
and `planner`; nothing in `gcs` but `gcs.cli` imports it.
"""
