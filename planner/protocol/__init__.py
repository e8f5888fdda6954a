"""What crosses the planner's boundary and how: the replan request and plans (`plan`), the
agents' messages (`messages`), their wire format (`wire_frame`: the header and version every
message shares; `wire_messages`: the agents' ADMM messages; `wire`: the station's request and
the agents' plans) and the transports that carry them (`transport`: in memory, with loss;
`zenoh_transport`: over eclipse-zenoh).

May import `planner.admm`, `planner.config` and `planner.exceptions`.
"""
