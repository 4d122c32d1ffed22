"""How high the swarm flies: the flight altitude above each vehicle's home, and its limit."""

from __future__ import annotations

import math

from protocol.errors import InputError

FLIGHT_ALTITUDE_M = 10.0
"""Vehicles take off to this many metres above their home and fly the formation there."""
MAX_FLIGHT_ALTITUDE_M = 500.0
"""A flight altitude beyond this is a typing error, not a formation flight."""


def flight_altitude(value: object, what: str = "--altitude") -> float:
    """value as a flight altitude in metres; InputError naming `what` if it is none."""
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not (number and math.isfinite(value) and 0 < value <= MAX_FLIGHT_ALTITUDE_M):
        raise InputError(f"{what} must be > 0 and at most {MAX_FLIGHT_ALTITUDE_M:g} m, got {value}")
    return float(value)
