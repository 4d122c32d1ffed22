"""The ground station process: discovers the vehicles, plans every phase of a scenario from the
positions they report, sends the orders, relays each vehicle's FORMATION_STATE to the vehicles
that sense it, and tallies each phase's figures.

Vehicles come and go: a flying vehicle lost (silent for lost_after_s) ends the phase being
flown, which is planned again for the vehicles left (or flown on with its slot empty, or the run
ends: `LossPolicy`); a vehicle that joins or comes back is admitted after admit_after_s of steady
frames with a fresh state, and included by the next plan.

Its parts: the roster (who flies), the pilots (what is done for a vehicle of each kind), the
inbox (what each frame received does), the relay (who hears whom), the clock (lockstep or real
time), the flight (the phase being flown) and the phase-end judge the batch simulator shares
(`gcs.evaluation.phase_end`).
"""

from __future__ import annotations

import dataclasses
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np

from gcs.evaluation.neighbours import sensing_radius
from gcs.evaluation.phase_end import PhaseEnd
from gcs.planning import formations
from gcs.planning.orders import goals, orders_for
from gcs.planning.scenario import Scenario, Step, phases_of
from gcs.station.beacon import Beacon
from gcs.station.clocks import POLL_S, Lockstep, RealTime
from gcs.station.config import StationConfig
from gcs.station.events import (
    Event,
    Landed,
    LinkSummary,
    PhaseFinished,
    PhaseStarted,
    VehicleKindFound,
)
from gcs.station.flight import Flight, PhaseResult
from gcs.station.inbox import Inbox
from gcs.station.membership import minimum_vehicles
from gcs.station.messages import is_follow
from gcs.station.observer import NullObserver, Observer
from gcs.station.pilots import Briefing, Pilots, recognise
from gcs.station.relay import Relay
from gcs.station.roster import Planned, Roster, StationError
from gcs.station.swarm import Swarm
from protocol.link import Link
from protocol.mavlink import VehicleId, dialect
from protocol.messages import heartbeat
from protocol.networks import Networks
from protocol.timers import Timer

__all__ = ["PhaseResult", "Station", "StationConfig", "StationError"]

DEAF_GRACE_S = 0.5
"""A turn may keep the station from its sockets this long and count as listening; longer, the
time is not counted as the vehicles' silence (docs/faults.md)."""
ROUNDS_S = 0.05
"""The rounds over every vehicle (orders to re-send, requests to repeat) are made at most this
often: at 1000 vehicles, on every turn of a busy loop they took a tenth of its time."""


class Station:
    """The GCS on an open Link, or on the Links of several networks (vehicles known by
    swarm-wide id, `protocol.mavlink.vehicle_id`). `check` is called on every turn of the loop
    (the launcher raises there when a child died); `observer` sees frames, events and scenes;
    `clock` gives monotonic seconds."""

    def __init__(
        self,
        link: Link | Networks,
        config: StationConfig,
        observer: Observer | None = None,
        check: Callable[[], None] = lambda: None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.networks = link if isinstance(link, Networks) else Networks([link])
        self.config = config
        self.observer = observer or NullObserver()
        self.networks.set_frame_hook(self.observer.frame)
        self.swarm = Swarm(config.origin)
        self.slot = 0
        self.now = clock
        self._check = check
        self._rounds = Timer(self.now())
        self._listened_s = self.now()
        """Until when the station's silence was accounted for (`_not_listened`)."""
        self._flight: Flight | None = None
        self._flying = threading.Lock()
        """Held while the phase flown changes, and while the beacon streams its setpoints: a
        setpoint of the phase just ended must not follow the new phase's."""
        self._phase_number = 0
        self._scenario: Scenario | None = None
        briefing = Briefing(
            config.sim,
            config.seed,
            config.lockstep,
            config.slot_rate,
            self.networks,
            config.altitude,
            config.ready_timeout_s,
            config.origin,
        )
        self.pilots = Pilots(briefing, self.swarm)
        self.relay = Relay(sensing_radius(config.sim.rule), self.pilots, self.now)
        self.clock = Lockstep(self) if config.lockstep else RealTime(self)
        self.roster = Roster(
            config, self.swarm, self.pilots, self.tell, self.now, lambda: self.clock.period
        )
        self.beacon = Beacon(
            self.networks,
            lambda: [heartbeat(dialect.MAV_TYPE_GCS), *self.clock.beat_messages()],
            keep=self._keep_setpoints,
        )
        self.inbox = Inbox(
            self.swarm,
            self.pilots,
            self.roster,
            self.clock,
            lambda: self._flight,
            self.tell,
            self.now,
        )

    @property
    def members(self) -> list[VehicleId]:
        """The swarm's vehicles by id: robot i of the plan flown is members[i]."""
        return self.roster.members

    @property
    def left_out(self) -> dict[VehicleId, str]:
        """Stock autopilots that refused arming or their mode (or never answered), and why."""
        return self.roster.left_out

    # -- the run ------------------------------------------------------------------------------

    def run(self, scenario: Scenario) -> list[PhaseResult]:
        """Gather the vehicles, then fly every phase of the scenario with whoever is there; the
        link's counters are the last event."""
        self._scenario = scenario
        self.roster.minimum = self.config.min_vehicles or minimum_vehicles(scenario)
        self.beacon.start()
        try:
            self._gather()
            results = []
            for step in scenario.steps:
                results += self._fly_step(step)
            self._land()
        finally:
            self.beacon.stop()
            self._flight = None
            self.tell(LinkSummary(self.summary()))
        return results

    def _gather(self) -> None:
        """Wait for config.vehicles vehicles ready (after wait_s, for at least the minimum). A
        GCS that takes over a swarm numbers its phases on from the newest phase a vehicle
        reports."""
        n, began = self.config.vehicles, self.now()

        def ready() -> bool:
            count = len(self.roster.ready())
            if count == n:
                return True
            if self.config.wait_s is not None and self.now() - began > self.config.wait_s:
                if count >= self.roster.minimum:
                    return True
                raise StationError(
                    f"{count} of {n} vehicles ready after {self.config.wait_s:g} s of waiting"
                )
            return False

        self.wait(ready)
        self.roster.members = self.roster.ready()
        states = [self.swarm.vehicles[s].state for s in self.members]
        self._phase_number = max(state.phase for state in states)
        self.slot = self.clock.first_slot(states)

    def _land(self) -> None:
        """The run is over: land the stock autopilots flying, and wait until they are down and
        disarmed (one not down within config.ready_timeout_s is given up)."""
        hosted = [key for key in self.roster.flying() if key in self.pilots.adopted]
        if not hosted:
            return
        began = self.now()
        self.pilots.land(hosted, began)  # the others keep the last phase's orders meanwhile
        self.wait(lambda: all(self.pilots.landed(key) for key in hosted))
        landed = [key for key in hosted if not self.swarm.vehicles[key].armed]
        not_landed = [key for key in hosted if key not in landed]
        self.tell(Landed(landed, not_landed, self.now() - began))

    def reported(self) -> np.ndarray:
        """The members' positions as they report them."""
        return self.swarm.positions(self.members)

    def _fly_step(self, step: Step) -> list[PhaseResult]:
        """Fly one conversion; when vehicles are lost or admitted, its phases not yet flown are
        planned again for the new swarm (the current one first, unless the policy leaves a
        hole)."""
        results: list[PhaseResult] = []
        done: set[str] = set()
        leader = None if step.leader is None else self.members[step.leader]
        phases = self._phases(step, leader, done)
        planned = next(phases, None)
        while planned is not None:
            result = self._fly(planned)
            results.append(result)
            if not result.interrupted:
                done.add(planned.phase.kind)
            flown = self._flight.orders
            changed, holed = self.roster.change(planned, result.interrupted, flown)
            if changed:
                phases = self._phases(step, leader, done)
            planned = holed or next(phases, None)
        return results

    def _phases(self, step: Step, leader: VehicleId | None, done: set[str]) -> Iterator[Planned]:
        """The step's phases not done yet, planned for the swarm as it is when the first is
        asked for; the operator's leader (a vehicle id) leads while it flies."""
        formation = formations.make(step.formation, len(self.members), self._scenario.area)
        index = self.roster.robot.get(leader)
        for phase in phases_of(dataclasses.replace(step, leader=index), formation, self.reported):
            if phase.kind not in done:
                yield Planned(phase, formation)

    def _fly(self, planned: Planned) -> PhaseResult:
        began, phase = self.now(), planned.phase
        orders = planned.orders or orders_for(phase, planned.formation, self.reported())
        self._phase_number += 1
        states = [self.swarm.vehicles[s].state for s in self.members]
        flight = Flight.start(self._phase_number, phase, orders, self.members, states)
        with self._flying:
            self._flight = flight
            self.tell(flight.plan())
            self._stream_orders()
        self.tell(PhaseStarted(flight.number, phase.name, self.slot, len(self.members)))
        self.clock.begin(flight)
        end = PhaseEnd(phase, self.config.sim)
        next_slot_s = self.now()
        while not end.ended and not self.roster.interrupting():
            # Late, the slot ends a period from now: a station behind real time must not burst.
            next_slot_s = max(next_slot_s + self.clock.period, self.now())
            end = end.after(self.clock.slot(flight, next_slot_s), self.reported())
        interrupted = self.roster.interrupting()
        final = self.reported()
        reached = end.reached and not interrupted
        report = flight.tally.report(
            phase.name, phase.estimated_cost, final, goals(orders, final), end.slots, reached
        )
        result = PhaseResult(report, self.now() - began, len(self.members), interrupted)
        self.tell(PhaseFinished(flight.number, result))
        return result

    def observe_slot(self, flight: Flight) -> None:
        """The slot's positions: who gets whose state, tally and scene."""
        positions = self.reported()
        index, present = self.relay.route(flight.members, flight.orders, positions)
        flight.tally.observe(positions, index, present, self.config.sim.collision_distance)
        self.observer.scene(time.time(), *flight.scene(positions))

    # -- the loop -----------------------------------------------------------------------------

    def wait(self, done: Callable[[], bool]) -> None:
        while not done():
            self.service(POLL_S)

    def service(self, timeout: float) -> None:
        """One turn: receive what is there (waiting up to timeout), then the periodic work.
        Relays are held back while a batch of frames is handled and leave together (one
        datagram per receiver, `Link.flush`), before and after the turn. A vehicle's silence is
        judged on the time the station listened (`_not_listened`)."""
        self.networks.flush()
        wait, began = max(timeout, 0.0), self.now()
        self._not_listened(began - self._listened_s)
        received = self.networks.poll(wait)
        polled = self.now()
        self._not_listened(polled - began - wait)  # a poll that overran: the process stalled
        for frame in received:
            self.inbox.frame(frame)
        self.networks.flush()
        now = self._listened_s = self.now()
        self._not_listened(now - polled)
        self.roster.find_lost(now)
        self._recognise(now)
        self.inbox.take(self.pilots.service(now))
        self.roster.leave_out_refused(now)
        self.roster.tell_waiting(now)
        self.roster.admit(now)
        if self._rounds.due(now, ROUNDS_S):
            self._ask_vehicles(now)
            self._stream_orders()
        self.clock.turn(now)
        self._check()

    def _not_listened(self, seconds: float) -> None:
        """The station did not read its sockets for this long (frames to handle, a long plan, a
        stall, a pause): beyond DEAF_GRACE_S, it is no vehicle's silence. The frames that queued
        meanwhile are read before the vehicles' silence reaches a loss again."""
        if seconds > DEAF_GRACE_S:
            self.swarm.not_listened(seconds - DEAF_GRACE_S)

    def _recognise(self, now: float) -> None:
        """Every vehicle found to be of a kind goes to its pilot."""
        for vehicle in recognise(self.swarm, now):
            self.tell(VehicleKindFound(vehicle.id, vehicle.kind, vehicle.reported))
            self.inbox.take(self.pilots.adopt(vehicle, now))

    def _ask_vehicles(self, now: float) -> None:
        """Bring to flight the vehicles that will fly or may join."""
        for key in self.roster.wanted() + self.roster.candidates(now):
            self.pilots.of(key).ask(self.swarm.vehicles[key], now)

    def _stream_orders(self) -> None:
        """Orders every config.order_period_s; FORMATION_FOLLOW until acknowledged, and again to
        a vehicle holding in its failsafe (its next order resumes it)."""
        flight, now, period = self._flight, self.now(), self.config.order_period_s
        if flight is None:
            return
        for i, (key, order) in enumerate(zip(flight.members, flight.messages, strict=True)):
            if key in self.roster.lost or now - flight.sent_s[i] < period:
                continue
            vehicle, pilot = self.swarm.vehicles[key], self.pilots.of(key)
            acknowledged = is_follow(order) and pilot.acknowledged(vehicle, order)
            if not acknowledged or vehicle.holding():
                self.inbox.take(pilot.order(vehicle, order, now))
            flight.sent_s[i] = now  # sent, or found acknowledged: looked at again in a period

    def _keep_setpoints(self) -> None:
        """On the beacon's thread: each setpoint streamed to a vehicle of ours again once it is
        config.order_period_s old, however long the loop's turn (stock autopilots' streams are
        their pilots')."""
        with self._flying:
            flight, now, own_rule = self._flight, self.now(), self.pilots.own_rule
            period = self.config.order_period_s
            if flight is None:
                return
            for i, (key, order) in enumerate(zip(flight.members, flight.messages, strict=True)):
                if is_follow(order) or now - flight.sent_s[i] < period:
                    continue
                if key not in self.roster.lost and self.pilots.of(key) is own_rule:
                    own_rule.order(self.swarm.vehicles[key], order, now)
                    flight.sent_s[i] = now

    # -- observer -----------------------------------------------------------------------------

    def tell(self, event: Event) -> None:
        """An event to the observer."""
        event.tell(self.observer, time.time())

    def summary(self) -> dict:
        """Link counters, refusals, and frames missing from each vehicle's sequence numbers."""
        missing = {s: v.missing_frames for s, v in self.swarm.vehicles.items()}
        return self.networks.summary() | {
            "refused": dict(self.inbox.refused),
            "missing_frames": sum(missing.values()),
        }
