"""How high the swarm flies: the flight altitude above each vehicle's home, and its limit."""

from __future__ import annotations

import math
from dataclasses import dataclass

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


@dataclass(frozen=True)
class Layers:
    """The swarm's flight altitudes: vehicle k flies at altitude + (k mod count) x step metres
    above its home, so that vehicles whose ways cross may fly them at different heights."""

    altitude: float = FLIGHT_ALTITUDE_M
    step: float = 0.0
    count: int = 1

    def __post_init__(self) -> None:
        flight_altitude(self.altitude)
        if not (math.isfinite(self.step) and self.step >= 0):
            raise InputError(f"--altitude-step must be >= 0 m, got {self.step}")
        if not (isinstance(self.count, int) and self.count >= 1):
            raise InputError(f"--altitude-layers must be a whole number >= 1, got {self.count}")
        flight_altitude(
            self.top, f"the top layer ({self.count} of {self.step:g} m from --altitude)"
        )

    @property
    def top(self) -> float:
        """The highest layer's altitude."""
        return self.altitude + (self.count - 1) * self.step

    def of(self, key: int) -> float:
        """Vehicle `key`'s flight altitude (its swarm-wide id: the same through re-plans)."""
        return self.altitude + (key % self.count) * self.step
