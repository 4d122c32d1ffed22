"""The station's two clocks, one strategy each: how a slot is flown and when states are relayed.

Lockstep: the station ticks slot k (FORMATION_TICK) once every vehicle has reported its decision
for slot k - 1 and those states are relayed, so the processes follow the batch simulator's
arithmetic exactly. Real time: vehicles decide on their own clocks, the station relays each state
as it arrives and samples the swarm at the slot rate, which it lowers when it falls behind real
time and raises again when it has room (`gcs.station.pace`); the vehicles take its rate from
FORMATION_CLOCK.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

from gcs.station.events import SlotRateChanged
from gcs.station.flight import Flight
from gcs.station.pace import Pace
from gcs.station.swarm import Tracked, is_pending
from protocol.mavlink import MAVLinkMessage, dialect

if TYPE_CHECKING:
    from gcs.station.loop import Station

POLL_S = 0.05
"""The longest the loop waits for frames in one turn."""


class Clock(ABC):
    """How the station paces its slots (`Station.clock`)."""

    def __init__(self, station: Station) -> None:
        self.station = station

    @property
    def period(self) -> float:
        """The slot period in seconds."""
        return 1.0 / self.station.config.slot_rate

    def beat_messages(self) -> list[MAVLinkMessage]:
        """What goes to every vehicle with the station's heartbeat."""
        return []

    @abstractmethod
    def first_slot(self, states: list[MAVLinkMessage]) -> int:
        """The slot to fly first, given the gathered members' states."""

    @abstractmethod
    def begin(self, flight: Flight) -> None:
        """The phase's orders are out: anything to do before its first slot."""

    @abstractmethod
    def slot(self, flight: Flight, until_s: float) -> bool:
        """Fly one slot, due to end at until_s; returns whether every flying vehicle settled."""

    @abstractmethod
    def state(self, sender: Tracked, state: MAVLinkMessage) -> None:
        """A member's state has come (or a hosted model's), and was counted."""

    @abstractmethod
    def turn(self, now: float) -> None:
        """Every turn of the loop."""


class Lockstep(Clock):
    """Slot k is ticked once every decision for slot k - 1 has come and been relayed."""

    def __init__(self, station: Station) -> None:
        super().__init__(station)
        self._tick: MAVLinkMessage | None = None
        self._tick_sent_s = 0.0

    def first_slot(self, states: list[MAVLinkMessage]) -> int:
        return max(s.slot + (0 if is_pending(s) else 1) for s in states)

    def begin(self, flight: Flight) -> None:
        """Wait for every vehicle to pursue its order."""
        station = self.station
        station.wait(lambda: flight.acknowledged(station.pilots, station.roster.lost))

    def slot(self, flight: Flight, until_s: float) -> bool:
        """Relay every state to its receivers, tick, wait for every decision."""
        station, vehicles = self.station, self.station.swarm.vehicles
        station.observe_slot(flight)
        for key in flight.members + station.roster.homing.ids():
            station.relay.relay(key, vehicles[key].state)
        slot = station.slot
        self._tick = dialect.MAVLink_formation_tick_message(slot, flight.number)
        self._tick_sent_s = now = station.now()
        moving = station.roster.moving()
        station.inbox.take(station.pilots.slot(moving, self._tick, now))
        station.wait(lambda: all(vehicles[s].decided(slot) for s in moving))
        self._tick = None
        station.slot += 1
        return all(vehicles[s].settled() for s in station.roster.flying())

    def state(self, sender: Tracked, state: MAVLinkMessage) -> None:
        """Relayed with the others when the next slot begins."""

    def turn(self, now: float) -> None:
        """Re-send the tick to the vehicles whose decision has not come."""
        if self._tick is None or now - self._tick_sent_s < self.station.config.retry_s:
            return
        self._tick_sent_s = now
        self.station.pilots.remind(self.station.roster.moving(), self._tick)


class RealTime(Clock):
    """The vehicles keep their own clocks; the station samples the swarm at its pace's rate."""

    def __init__(self, station: Station) -> None:
        super().__init__(station)
        self.pace = Pace(station.config.slot_rate)

    @property
    def period(self) -> float:
        return self.pace.period

    def beat_messages(self) -> list[MAVLinkMessage]:
        return [dialect.MAVLink_formation_clock_message(self.pace.rate)]

    def first_slot(self, states: list[MAVLinkMessage]) -> int:
        return self.station.slot

    def begin(self, flight: Flight) -> None:
        """Route the states from the start."""
        self.station.route(flight, self.station.reported())

    def slot(self, flight: Flight, until_s: float) -> bool:
        """Let the vehicles run until the slot's end, then sample the swarm."""
        station, roster = self.station, self.station.roster
        station.service(max(0.0, min(until_s - station.now(), POLL_S)))  # late, one turn still
        while station.now() < until_s and not roster.interrupting():
            station.service(min(until_s - station.now(), POLL_S))
        if roster.interrupting():
            return False
        station.observe_slot(flight)
        self._keep_pace()
        station.slot += 1
        station.inbox.take(station.pilots.slot(roster.moving(), None, station.now()))
        vehicles = station.swarm.vehicles
        settled = all(vehicles[s].settled() for s, _ in flight.flying(roster.lost))
        return flight.acknowledged(station.pilots, roster.lost) and settled

    def _keep_pace(self) -> None:
        """A new rate goes to every vehicle at once, and is told."""
        change = self.pace.slot_ended(self.station.now(), time.process_time())
        if change is not None:
            self.station.networks.broadcast(*self.beat_messages())
            self.station.pilots.paced(change.rate)
            self.station.tell(SlotRateChanged(change.rate, change.behind, change.text))

    def state(self, sender: Tracked, state: MAVLinkMessage) -> None:
        """Relayed at once."""
        self.station.relay.relay(sender.id, state)

    def turn(self, now: float) -> None:
        """Nothing: the vehicles keep their own clocks."""
