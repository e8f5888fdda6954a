"""The safety layer: separation of executed motion in continuous time (`continuous`), what
every drone knows without a message (`commitment`), a drone's own constraints
(`constraints`), its two candidates (`candidates`) and the certificate a plan must pass
(`certificate`).

May import `planner.protocol`, `planner.admm`, `planner.config` and `planner.exceptions`.
"""
