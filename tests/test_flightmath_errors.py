"""One error base: every package's errors are SwarmGcsErrors; config-file errors share a shape."""

from __future__ import annotations

import pytest

import gcs.exceptions
import planner.exceptions
import sim.exceptions
from flightmath.errors import ConfigFileError, SwarmGcsError


def test_message_names_the_file_the_key_and_what_was_expected() -> None:
    e = ConfigFileError("scn.toml", "planner.horizon", "an integer >= 2", 0)
    assert str(e) == "scn.toml: planner.horizon: expected an integer >= 2, got 0"
    assert (e.path, e.key, e.got) == ("scn.toml", "planner.horizon", 0)
    assert str(ConfigFileError("f.toml", "drones", "a list")) == "f.toml: drones: expected a list"


@pytest.mark.parametrize(
    ("error", "package_base"),
    [
        (planner.exceptions.ScenarioError("s.toml", "k", "x", 1), planner.exceptions.PlannerError),
        (gcs.exceptions.FleetConfigError("f.toml", "k", "x", 1), gcs.exceptions.GcsError),
    ],
)
def test_config_errors_of_every_package_share_the_base(
    error: ConfigFileError, package_base: type[Exception]
) -> None:
    assert isinstance(error, ConfigFileError)
    assert isinstance(error, package_base)
    assert isinstance(error, SwarmGcsError)
    assert error.key == "k" and error.expected == "x"


def test_every_package_base_is_a_swarm_gcs_error() -> None:
    for base in (planner.exceptions.PlannerError, gcs.exceptions.GcsError, sim.exceptions.SimError):
        assert issubclass(base, SwarmGcsError)
    leaves = [
        planner.exceptions.ConfigurationError("bad"),
        planner.exceptions.SolverError("prediction", "primal infeasible"),
        sim.exceptions.ParamsError("mass", -1.0, "> 0"),
        sim.exceptions.SpawnError(0, "yaw", float("nan"), "a finite angle in rad"),
        gcs.exceptions.VehicleCommandError(1, "arm", "denied"),
    ]
    assert all(isinstance(e, SwarmGcsError) for e in leaves)
