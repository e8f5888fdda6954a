"""What crosses the planner's boundary and how: the replan request and plans (`plan`), the
agents' messages (`messages`), their wire format (`wire`) and the transports that carry them
(`transport`: in memory, with loss; `zenoh_transport`: over eclipse-zenoh).

May import `planner.admm`, `planner.config` and `planner.exceptions`.
"""
