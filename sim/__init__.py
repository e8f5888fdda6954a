"""swarm-gcs simulator: MAVLink-speaking quadrotors that stand in for PX4 vehicles."""
