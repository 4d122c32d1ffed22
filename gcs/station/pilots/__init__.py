"""Vehicle kinds: everything the station does for one vehicle goes through the pilot of its kind
(`Pilot`), so the station holds no branch on a vehicle's kind.

`OwnRule` flies the vehicles that speak our dialect and run the follower rule themselves (any
vehicle that sends a FORMATION_STATE), and every vehicle of no kind yet. The stock autopilots,
whose rule the station hosts (`hosted`), are recognised by the autopilot their HEARTBEAT names:
PILOTS.

Adding a kind (another autopilot, a real PX4's quirk): a module in this package with a `Pilot`
subclass (for a stock autopilot, a `Hosted` one naming its kind, its setpoint mode, its steps to
flight and whether setpoints stream on the ground, as `px4` does), and its line in PILOTS.
"""

from __future__ import annotations

from collections.abc import Iterable

from gcs.control.requests import Action
from gcs.station.pilots.ardupilot import ArduPilot
from gcs.station.pilots.own_rule import OwnRule
from gcs.station.pilots.pilot import Briefing, Pilot, Taken
from gcs.station.pilots.px4 import Px4
from gcs.station.swarm import Swarm, Tracked
from protocol.mavlink import MAVLinkMessage, VehicleId, dialect

PILOTS: dict[int, type[Pilot]] = {
    dialect.MAV_AUTOPILOT_PX4: Px4,
    dialect.MAV_AUTOPILOT_ARDUPILOTMEGA: ArduPilot,
}
"""The pilot of each kind recognised by its HEARTBEAT's autopilot."""


def recognise(swarm: Swarm, now: float) -> list[Tracked]:
    """The vehicles of no kind yet found to be of a kind in PILOTS now, their kind set."""
    found = [
        vehicle
        for vehicle in swarm.vehicles.values()
        if vehicle.kind is None
        and not vehicle.lost
        and vehicle.autopilot in PILOTS
        and PILOTS[vehicle.autopilot].recognises(vehicle, now)
    ]
    for vehicle in found:
        vehicle.kind = PILOTS[vehicle.autopilot].kind
    return found


class Pilots:
    """A station's pilot of every kind, and which one flies each vehicle: the one that adopted
    it, else `OwnRule`. Calls about several vehicles go to each pilot with its own (own rule
    first)."""

    def __init__(self, briefing: Briefing, swarm: Swarm) -> None:
        self.own_rule = OwnRule(briefing, hosted_autopilots=PILOTS.keys())
        self._of_kind = {pilot.kind: pilot(briefing) for pilot in PILOTS.values()}
        self._swarm = swarm
        self.adopted: dict[VehicleId, Pilot] = {}
        """The vehicles a pilot other than `OwnRule` flies."""

    def of(self, key: VehicleId) -> Pilot:
        return self.adopted.get(key, self.own_rule)

    def acknowledged(self, key: VehicleId, order: MAVLinkMessage) -> bool:
        """`Pilot.acknowledged` by the vehicle's pilot."""
        return self.of(key).acknowledged(self._swarm.vehicles[key], order)

    def ready(self, key: VehicleId) -> bool:
        """`Pilot.ready` by the vehicle's pilot."""
        return self.of(key).ready(self._swarm.vehicles[key])

    def _each(self) -> list[Pilot]:
        return [self.own_rule, *self._of_kind.values()]

    def _grouped(self, keys: Iterable[VehicleId]) -> list[tuple[Pilot, list[VehicleId]]]:
        """Every pilot with its vehicles among keys, in their order."""
        groups: dict[Pilot, list[VehicleId]] = {pilot: [] for pilot in self._each()}
        for key in keys:
            groups[self.of(key)].append(key)
        return list(groups.items())

    def adopt(self, vehicle: Tracked, now: float) -> list[Taken]:
        """A vehicle just recognised goes to its kind's pilot; returns what it says first."""
        pilot = self.adopted[vehicle.id] = self._of_kind[vehicle.kind]
        return pilot.adopt(vehicle, now)

    def drop(self, key: VehicleId) -> None:
        """A lost vehicle: flown by `OwnRule` until it is recognised again."""
        self.of(key).drop(key)
        self.adopted.pop(key, None)

    def failures(self) -> dict[VehicleId, str]:
        return {key: why for pilot in self._each() for key, why in pilot.failures().items()}

    def waiting(self, now: float) -> dict[VehicleId, tuple[str, float]]:
        return {key: w for pilot in self._each() for key, w in pilot.waiting(now).items()}

    def land(self, keys: Iterable[VehicleId], now: float) -> None:
        """`Pilot.land` of these vehicles."""
        vehicles = self._swarm.vehicles
        for pilot, group in self._grouped(keys):
            pilot.land([vehicles[key] for key in group], now)

    def act(self, key: VehicleId, action: Action, now: float) -> int | None:
        """`Pilot.act` by the vehicle's pilot."""
        return self.of(key).act(self._swarm.vehicles[key], action, now)

    def take_off(self, key: VehicleId, altitude: float, now: float) -> int | None:
        """`Pilot.take_off` by the vehicle's pilot."""
        return self.of(key).take_off(self._swarm.vehicles[key], altitude, now)

    def landed(self, key: VehicleId) -> bool:
        """`Pilot.landed` by the vehicle's pilot."""
        return self.of(key).landed(self._swarm.vehicles[key])

    def service(self, now: float) -> list[Taken]:
        return [taken for pilot in self._each() for taken in pilot.service(now)]

    def paced(self, slot_rate: float) -> None:
        for pilot in self._each():
            pilot.paced(slot_rate)

    def slot(
        self, keys: Iterable[VehicleId], tick: MAVLinkMessage | None, now: float
    ) -> list[Taken]:
        """`Pilot.slot` of these flying vehicles."""
        vehicles = self._swarm.vehicles
        return [
            taken
            for pilot, group in self._grouped(keys)
            for taken in pilot.slot([vehicles[key] for key in group], tick, now)
        ]

    def remind(self, keys: Iterable[VehicleId], tick: MAVLinkMessage) -> None:
        vehicles = self._swarm.vehicles
        for pilot, group in self._grouped(keys):
            pilot.remind([vehicles[key] for key in group], tick)

    def relay(
        self, state: MAVLinkMessage, sender: VehicleId, receivers: Iterable[VehicleId], now: float
    ) -> None:
        for pilot, group in self._grouped(receivers):
            if group:
                pilot.relay(state, sender, group, now)


__all__ = ["PILOTS", "Briefing", "Pilot", "Pilots", "Taken", "recognise"]
