"""The phase's orders on their way to the vehicles (`OrderStream`): sent again every
`StationConfig.order_period_s`, from the station's loop and, for the setpoints our vehicles
time, from the beacon's thread as well, however long the loop's turn."""

from __future__ import annotations

from collections.abc import Callable

from gcs.station.flight import Flight
from gcs.station.messages import is_follow
from gcs.station.pilots import Pilots, Taken
from gcs.station.roster import Roster
from gcs.station.swarm import Swarm


class OrderStream:
    """The station's: `take` hands the states a pilot makes to its inbox, `clock` its time."""

    def __init__(
        self,
        swarm: Swarm,
        roster: Roster,
        pilots: Pilots,
        period_s: float,
        take: Callable[[list[Taken]], None],
        clock: Callable[[], float],
    ) -> None:
        self.swarm, self.roster, self.pilots, self.period_s = swarm, roster, pilots, period_s
        self._take, self._clock = take, clock

    def send(self, flight: Flight) -> None:
        """The orders due; FORMATION_FOLLOW until acknowledged, and again to a vehicle holding
        in its failsafe (its next order resumes it)."""
        now = self._clock()
        for i, (key, order) in enumerate(zip(flight.members, flight.messages, strict=True)):
            if key in self.roster.lost or now - flight.sent_s[i] < self.period_s:
                continue
            vehicle, pilot = self.swarm.vehicles[key], self.pilots.of(key)
            acknowledged = is_follow(order) and pilot.acknowledged(vehicle, order)
            if not acknowledged or vehicle.holding():
                self._take(pilot.order(vehicle, order, now))
            flight.sent_s[i] = now  # sent, or found acknowledged: looked at again in a period

    def send_home(self) -> None:
        """The setpoints of the vehicles flying home that are due (`Homing.due`)."""
        now = self._clock()
        for key, order in self.roster.homing.due(now, self.period_s):
            self._take(self.pilots.of(key).order(self.swarm.vehicles[key], order, now))

    def keep_setpoints(self, flight: Flight) -> None:
        """On the beacon's thread: each setpoint streamed to a vehicle of ours again once it is
        a period old (stock autopilots' streams are their pilots')."""
        now, own_rule = self._clock(), self.pilots.own_rule
        for i, (key, order) in enumerate(zip(flight.members, flight.messages, strict=True)):
            if is_follow(order) or now - flight.sent_s[i] < self.period_s:
                continue
            if key not in self.roster.lost and self.pilots.of(key) is own_rule:
                own_rule.order(self.swarm.vehicles[key], order, now)
                flight.sent_s[i] = now
