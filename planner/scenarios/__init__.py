"""Scenario files and missions: reading and checking scenarios and `--set` overrides, the
generator of fleets of any size and its TOML writer, and where each drone is heading
(`mission`).

May import `planner.config` and `planner.exceptions` only.
"""
