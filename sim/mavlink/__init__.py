"""The simulated vehicle's MAVLink endpoint above the codec (`sim.link`): its telemetry table
(`telemetry`), command handlers (`commands`), parameter protocol (`param_protocol`) and the
offboard setpoints it reads (`offboard`), as PX4 implements them.

May import `sim.autopilot`, `sim.physics`, `sim.link`, `sim.params` and `sim.exceptions`.
"""
