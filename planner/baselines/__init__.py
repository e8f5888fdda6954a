"""Baselines the ADMM is judged by: one centralised solve of each round's linearised problem.

May import `planner.admm`, `planner.config` and `planner.exceptions`.
"""
