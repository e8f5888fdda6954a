"""Scenario files and missions: the one configuration reader (`reader`: TOML, pydantic, `--set`
overrides, errors that name file, key, value and expectation) that scenario files (`scenario`,
`checks`) and the station's fleet file (gcs.config.fleet) both use, the generator of fleets of
any size and its TOML writer, and where each drone is heading (`mission`).

May import `planner.config` and `planner.exceptions` only.
"""
