"""Baselines the ADMM is judged by: one centralised solve of each round's linearised problem
(`centralised`) and the prediction cost both are judged by (`cost`).

May import `planner.admm`, `planner.config` and `planner.exceptions`.
"""
