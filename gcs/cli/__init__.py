"""The `swarm-gcs` command line: one module per subcommand, each a thin `configure(parser)`
and `run(args) -> int` over library calls; `main` dispatches to them.

May import every other part of `gcs` (it is the top layer), `planner` and, for
`swarm-gcs vehicles`, the simulator's own command line (`sim.cli`).
"""
