"""The vehicles flying home on a low battery (`Homing`): out of the swarm's plan, each is sent a
position setpoint at its home and flies there by the follower rule, an obstacle the swarm's
vehicles sense (and it senses them: `gcs.station.relay`), until it is there and lands."""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs.station.swarm import Tracked
from protocol.mavlink import MAVLinkMessage, VehicleId, network_of
from protocol.messages import position_target

HOME_TOLERANCE_M = 0.5
"""A vehicle within this of its home, settled there, is home."""


@dataclass
class Homeward:
    """One vehicle's way home: its order, when it was last sent, and when it was sent home."""

    order: MAVLinkMessage
    sent_s: float
    since_s: float


class Homing:
    """The vehicles on their way home, by id."""

    def __init__(self) -> None:
        self.vehicles: dict[VehicleId, Homeward] = {}
        self.sent: set[VehicleId] = set()
        """Every vehicle sent home so far."""

    def __contains__(self, key: VehicleId) -> bool:
        return key in self.vehicles

    def ids(self) -> list[VehicleId]:
        return list(self.vehicles)

    def send(self, key: VehicleId, home: tuple[float, float], now: float) -> MAVLinkMessage:
        """Send a vehicle home: its order, a setpoint at home, is due at once and again every
        period (`due`)."""
        order = position_target(network_of(key)[1], *home)
        self.vehicles[key] = Homeward(order, -math.inf, now)
        self.sent.add(key)
        return order

    def goals(self) -> dict[VehicleId, tuple[float, float]]:
        """Each one's home."""
        return {key: (way.order.x, way.order.y) for key, way in self.vehicles.items()}

    def due(self, now: float, period_s: float) -> list[tuple[VehicleId, MAVLinkMessage]]:
        """The orders a period old, as sent again now."""
        due = []
        for key, way in self.vehicles.items():
            if now - way.sent_s >= period_s:
                way.sent_s = now
                due.append((key, way.order))
        return due

    def arrived(self, vehicles: dict[VehicleId, Tracked]) -> list[VehicleId]:
        """The vehicles settled within HOME_TOLERANCE_M of their homes."""
        return [key for key, way in self.vehicles.items() if _home(vehicles[key], way.order)]

    def end(self, key: VehicleId) -> float:
        """It flies home no more (there, lost or landed); returns how long it flew home from."""
        return self.vehicles.pop(key).since_s


def _home(vehicle: Tracked, order: MAVLinkMessage) -> bool:
    if not vehicle.settled() or vehicle.state is None:
        return False
    x, y = vehicle.position
    return (x - order.x) ** 2 + (y - order.y) ** 2 <= HOME_TOLERANCE_M**2
