"""The autopilot adapters' errors (leaves of the gcs exception tree)."""

from __future__ import annotations

from gcs.exceptions import GcsError, VehicleCommandError


class VehicleNotReadyError(GcsError):
    """A vehicle answers (its heartbeat names its autopilot) but is not ready to fly in time.

    Attributes:
        vehicle: Index of the vehicle in the fleet.
        autopilot: The autopilot's name, e.g. "ArduPilot".
        missing: What it still lacks, e.g. "no position estimate yet (waiting for GPS)".
        timeout: How long the station waited [s].
    """

    def __init__(self, vehicle: int, autopilot: str, missing: str, timeout: float) -> None:
        self.vehicle = vehicle
        self.autopilot = autopilot
        self.missing = missing
        self.timeout = timeout
        super().__init__(
            f"vehicle {vehicle} ({autopilot}): heartbeat seen, {missing} after {timeout:g} s; "
            "wait for the vehicle to be ready (ArduCopter needs about 40 s for GPS after power-on)"
            " or raise station.ready_timeout"
        )


class AutopilotParameterError(VehicleCommandError):
    """A parameter the station needs could not be set (or did not read back as set).

    Attributes:
        name: The parameter, e.g. "GUID_OPTIONS".
        expected: What the station needs, in words (e.g. "bit 3 (8) set").
        got: The value read back (None when it could not be read).
        why: What the station needs it for.
    """

    def __init__(
        self, vehicle: int, name: str, expected: str, got: float | None, why: str
    ) -> None:
        self.name = name
        self.expected = expected
        self.got = got
        self.why = why
        seen = "could not be read" if got is None else f"reads back {got:g}"
        super().__init__(
            vehicle,
            f"set {name}",
            f"{name} must have {expected} ({why}) but {seen}; set it on the vehicle "
            "(e.g. with MAVProxy: param set "
            f"{name} ...) or check that the vehicle accepts parameter writes",
        )
