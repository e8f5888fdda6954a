"""swarm-gcs planner: the seed's distributed ADMM collision-free trajectory planner (pure maths)."""
