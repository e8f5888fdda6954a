"""Onboard execution: each drone flies itself on its companion computer, the station supervises.

`companion.Companion` is one drone's side (`swarm-gcs onboard`): its autopilot link, its
planner agent, its committed plan and setpoint stream, a one-vehicle ground station whose
planner (`onboard_planner.OnboardPlanner`) plans with the other companions over zenoh from the
states they publish (`messages.DroneReport`), its rounds clocked by time. `supervisor.Supervisor`
is the station's side: the mission order (start time, fly / hold / land), goal changes and the
fleet as the companions report it.

May import gcs.station and everything below it, and planner; not gcs.cli or gcs.simflight.
"""
