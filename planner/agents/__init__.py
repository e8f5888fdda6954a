"""The planner agents: one drone's ADMM agent (`agent`: predict, coordinate, mediate, stop,
certify) and what it keeps and computes beside its ADMM (`coupling`: the neighbours it couples
with; `round_constraints`: the round's other fixed constraints; `pacing`: the room its failsafe
braking needs; `progress`: its corridor leg and the step aside out of a deadlock;
`warm_start`: what the next round is linearised about), the round protocol over a Transport
(`runner`), the whole fleet in one process (`fleet`) and the agents of one process over zenoh
(`host`).

May import `planner.safety`, `planner.protocol`, `planner.admm`, `planner.graph`,
`planner.config` and `planner.exceptions`.
"""
