"""The seed's ADMM steps, as maths: the double-integrator model and its terminal weight
(`model`), the prediction QP (`prediction`), the coordination projections (`coordination`),
linearised collision constraints (`linearisation`), the duals carried between rounds
(`duals`), commands from a plan (`commands`), the consistent stopping rule (`stopping`), the
flight area's rows of the prediction QP (`area_rows`) and its exact solve with them
(`area_solve`), and obstacles (`obstacles`).

May import `planner.config`, `planner.world`, `planner.exceptions` and `flightmath` only: no
messages, no network.
"""
