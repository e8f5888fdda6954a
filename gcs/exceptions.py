"""The ground station's exception tree: one base, one leaf per cause, messages that say the fix."""

from __future__ import annotations

from flightmath.errors import ConfigFileError, SwarmGcsError


class GcsError(SwarmGcsError):
    """Base class of every error the gcs package raises."""


class FleetConfigError(ConfigFileError, GcsError):
    """A fleet file (FLEET.toml) is malformed.

    Attributes:
        path: The fleet file.
        key: The dotted key at fault, e.g. "vehicles[2].url" or "station.setpoint_rate".
        expected: What the key should hold.
        got: The value found, or None when the key is missing.
    """


class VehicleConnectionError(GcsError):
    """A vehicle did not answer on its MAVLink URL in time.

    Attributes:
        vehicle: Index of the vehicle in the fleet.
        url: The MAVLink connection URL tried.
        timeout: How long it waited in [s].
    """

    def __init__(self, vehicle: int, url: str, timeout: float) -> None:
        self.vehicle = vehicle
        self.url = url
        self.timeout = timeout
        super().__init__(
            f"vehicle {vehicle}: no autopilot heartbeat on {url} within {timeout:g} s; "
            "check the URL, the port and that the vehicle is powered"
        )


class VehicleCommandError(GcsError):
    """A vehicle refused a command (arm, takeoff, offboard start, hold, land).

    Attributes:
        vehicle: Index of the vehicle in the fleet.
        command: The command, e.g. "arm".
        reason: What the vehicle (or MAVSDK) said.
    """

    def __init__(self, vehicle: int, command: str, reason: str) -> None:
        self.vehicle = vehicle
        self.command = command
        self.reason = reason
        super().__init__(f"vehicle {vehicle}: {command} failed: {reason}")


class PlannerUnavailableError(GcsError):
    """The planner is gone and could not be started again: the fleet must hold.

    Attributes:
        reason: What happened to it (exit code, restarts tried).
    """

    def __init__(self, reason: str) -> None:
        self.reason = reason
        super().__init__(
            f"the planner is gone and could not be restarted ({reason}): holding the fleet; "
            "check the planner worker's log and the machine's memory"
        )


class OperatorCommandError(GcsError):
    """An operator's command the station cannot carry out now (the console answers 409).

    Attributes:
        command: The command, e.g. "hold".
        reason: Why, and what to do instead.
    """

    def __init__(self, command: str, reason: str) -> None:
        self.command = command
        self.reason = reason
        super().__init__(f"{command}: {reason}")


class RunDirectoryError(GcsError):
    """A run directory `swarm-gcs view` cannot replay.

    Attributes:
        path: The file or directory at fault.
        reason: What is wrong with it and what was expected.
    """

    def __init__(self, path: object, reason: str) -> None:
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")
