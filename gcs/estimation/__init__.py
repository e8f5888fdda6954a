"""From what vehicles report to states in the fleet frame (x north, y east, z up): frames
(local NED, geodetic), GPS drift correction, velocity bias removal and the estimation margin.

May import `gcs.config`, `gcs.exceptions` and `flightmath` only.
"""
