"""How the vehicle refuses what a client asks: a command gets an ACK, a message is only counted.

Raised by the firmware and the protocol handlers, caught by :mod:`sim.mavlink.commands` (which
answers the MAV_RESULT) and by :class:`sim.vehicle.SimVehicle` (which logs and counts the message);
neither ever leaves the vehicle.
"""

from __future__ import annotations


class CommandRejected(Exception):
    """A command the vehicle refuses, with the MAV_RESULT to answer and why.

    Attributes:
        result: MAV_RESULT code (DENIED, TEMPORARILY_REJECTED, UNSUPPORTED, ...).
        reason: Human-readable cause, logged with the ACK.
    """

    def __init__(self, result: int, reason: str) -> None:
        self.result = result
        self.reason = reason
        super().__init__(reason)


class MessageRejected(Exception):
    """A message that is malformed or asks for what is not flown (logged, counted, dropped)."""
