"""What the station does with each frame it receives, and with each state a pilot makes for one
of its vehicles: the swarm's bookkeeping, the vehicle's pilot told, events, the move counted and
the state handed to the clock; what it will not use is refused and counted."""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from gcs.station.clocks import Clock
from gcs.station.events import Event, RefusedInput, VehicleFound, VehicleStatus
from gcs.station.flight import Flight
from gcs.station.pilots import Pilots, Taken
from gcs.station.roster import Roster
from gcs.station.swarm import Heard, Swarm, Tracked
from protocol.link import Received
from protocol.mavlink import MAVLinkMessage, vehicle_id


class Inbox:
    """The station's: `slots` is its clock (which relays states), `flight()` the phase being
    flown (None: none), `event` tells its observer, `clock` its time, `acknowledged` its
    operator's (every COMMAND_ACK)."""

    def __init__(
        self,
        swarm: Swarm,
        pilots: Pilots,
        roster: Roster,
        slots: Clock,
        flight: Callable[[], Flight | None],
        event: Callable[[Event], None],
        clock: Callable[[], float],
        acknowledged: Callable[[Tracked, MAVLinkMessage], None],
    ) -> None:
        self.swarm, self.pilots, self.roster, self._slots = swarm, pilots, roster, slots
        self._flight, self._event, self._clock = flight, event, clock
        self._acknowledged = acknowledged
        self.refused: Counter[str] = Counter()

    def frame(self, received: Received) -> None:
        msg = received.msg
        news, vehicle = self.swarm.heard(msg, self._clock(), received.network)
        if news == Heard.FOUND:
            self._event(VehicleFound(vehicle.id, list(received.peer)))
        elif news is not None:
            self.refuse(f"{msg.get_type()} {news}", msg, received.network)
            return
        if vehicle is None:
            return
        if msg.get_type() == "STATUSTEXT":
            text = vehicle.statustext(msg)
            if text is not None:
                self._event(VehicleStatus(vehicle.id, msg.severity, text))
        self.pilots.of(vehicle.id).heard(vehicle, msg, self._clock())
        if msg.get_type() == "FORMATION_STATE":
            self._state(vehicle, msg)
        elif msg.get_type() == "COMMAND_ACK":
            self._acknowledged(vehicle, msg)

    def take(self, states: list[Taken]) -> None:
        """States the pilots made for their vehicles (hosted models'), taken as received."""
        for key, state in states:
            self._state(self.swarm.taken(key, state), state)

    def _state(self, vehicle: Tracked, msg: MAVLinkMessage) -> None:
        """A vehicle's FORMATION_STATE (or a hosted one's): counted, and to the clock (a vehicle
        flying home's, to the clock only)."""
        if vehicle.id in self.roster.homing:
            self._slots.state(vehicle, msg)
            return
        robot = self.roster.robot.get(vehicle.id)
        if robot is None and self.roster.members:
            if self.roster.room() <= 0:
                self.refuse("state from a vehicle outside the swarm", msg, vehicle.network)
            return
        flight = self._flight()
        if flight is not None:
            flight.moved(vehicle.id, robot, msg)
        self._slots.state(vehicle, msg)

    def refuse(self, reason: str, msg: MAVLinkMessage, network: int) -> None:
        self.refused[reason] += 1
        sender = vehicle_id(network, msg.get_srcSystem())
        self._event(RefusedInput(reason, sender))
