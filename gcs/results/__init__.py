"""Results of a flight: the summary.json contract, CSVs, plots, MAVLink tlogs and the live
terminal view.

May import `gcs.station` (the live view and summaries read the station's log), the layers
below it, `planner` and `flightmath`.
"""
