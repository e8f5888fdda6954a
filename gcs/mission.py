"""The ground station's mission is the planner's: `planner.mission` (re-exported here).

Kept only so that `gcs.station` can import `gcs.mission.Mission` until it imports
`planner.mission` directly; it adds nothing (missions are in the fleet frame on both sides).
"""

from __future__ import annotations

from planner.mission import WAYPOINT_SPEED, Mission

__all__ = ["WAYPOINT_SPEED", "Mission"]
