"""How our own vehicles go up and down: a vertical take-off to the flight altitude, the formation
flown there on the plane, a vertical landing (`Vertical`, pure: the caller says how long). While
one climbs or descends it makes no move on the plane, so its neighbours stay apart. A vehicle
armed and never taken off flies on the plane at altitude 0, as the paper's ground robots do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from protocol.mavlink import dialect

CLIMB_RATE = 3.0
"""m/s up (PX4's MPC_Z_VEL_MAX_UP)."""
DESCENT_RATE = 1.0
"""m/s down (PX4's MPC_Z_VEL_MAX_DN)."""
ON_GROUND = dialect.MAV_LANDED_STATE_ON_GROUND
TAKING_OFF = dialect.MAV_LANDED_STATE_TAKEOFF
IN_AIR = dialect.MAV_LANDED_STATE_IN_AIR
LANDING = dialect.MAV_LANDED_STATE_LANDING


def toward(value: float, target: float, step: float) -> float:
    """value moved toward target by at most step."""
    return target if abs(target - value) <= step else value + math.copysign(step, target - value)


@dataclass(frozen=True)
class Vertical:
    """flight: ON_GROUND, TAKING_OFF, IN_AIR or LANDING (MAV_LANDED_STATE); altitude and target:
    metres above home; speed: m/s up."""

    flight: int = ON_GROUND
    altitude: float = 0.0
    target: float = 0.0
    speed: float = 0.0

    @property
    def airborne(self) -> bool:
        return self.flight != ON_GROUND

    @property
    def moving_vertically(self) -> bool:
        """Taking off or landing: no move on the plane."""
        return self.flight in (TAKING_OFF, LANDING)


def taken_off(vertical: Vertical, altitude: float) -> Vertical:
    """Up to altitude: a take-off from the ground (or from a landing, called off), a new
    altitude in the air."""
    flight = IN_AIR if vertical.flight == IN_AIR else TAKING_OFF
    return replace(vertical, flight=flight, target=altitude)


def landing(vertical: Vertical) -> Vertical:
    """Down to the ground where it is."""
    return replace(vertical, flight=LANDING, target=0.0)


def flown(vertical: Vertical, seconds: float, climb_rate: float, descent_rate: float) -> Vertical:
    """After `seconds` on its way: a take-off ends at its altitude (IN_AIR), a landing on the
    ground (ON_GROUND: touched down)."""
    if not vertical.airborne or seconds <= 0:
        return vertical if vertical.speed == 0.0 else replace(vertical, speed=0.0)
    rate = climb_rate if vertical.target > vertical.altitude else descent_rate
    altitude = toward(vertical.altitude, vertical.target, rate * seconds)
    flight = vertical.flight
    if altitude == vertical.target:
        flight = ON_GROUND if flight == LANDING else IN_AIR
    speed = (altitude - vertical.altitude) / seconds
    return Vertical(flight, altitude, vertical.target, speed)
