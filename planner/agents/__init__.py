"""The planner agents: one drone's ADMM agent (`agent`: predict, coordinate, mediate, stop,
certify), the round protocol over a Transport (`runner`), the whole fleet in one process
(`fleet`) and the agents of one process over zenoh (`host`).

May import `planner.safety`, `planner.protocol`, `planner.admm`, `planner.graph`,
`planner.config` and `planner.exceptions`.
"""
