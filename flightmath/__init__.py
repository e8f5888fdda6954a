"""Maths and errors shared by the station, the simulator and the planner.

``planner``, ``sim`` and ``gcs`` may all import this package; it imports none of them, so the
simulator stays drivable by any MAVLink client and the station needs none of its internals.
"""
