"""swarm-gcs ground station: MAVLink links, the MPC loop, setpoints, results and the CLI."""
