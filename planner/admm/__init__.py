"""The seed's ADMM steps, as maths: the double-integrator model and its terminal weight
(`model`), the prediction QP (`prediction`), the coordination projections (`coordination`),
linearised collision constraints (`linearisation`), the duals carried between rounds
(`duals`), commands from a plan (`commands`) and the consistent stopping rule (`stopping`).

May import `planner.config` and `planner.exceptions` only: no messages, no network.
"""
