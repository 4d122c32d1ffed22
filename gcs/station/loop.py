"""The ground station process: discovers the vehicles, plans every phase of its agenda (the
scenario, as the operator changes it) from the positions they report, sends the orders, relays
each vehicle's FORMATION_STATE to the vehicles that sense it, and tallies each phase's figures.

Vehicles come and go (docs/faults.md): a loss ends the phase flown, planned again for those
left (`LossPolicy`); a vehicle that joins or comes back is included by the next plan.

Its parts: the roster (who flies), the pilots (for each kind of vehicle), the inbox (each frame
received), the relay (who hears whom), the clock (lockstep or real time), the agenda and planner
(what is flown next), the operator, the flight (the phase flown), its order stream, and the
phase-end judge the batch simulator shares (`gcs.evaluation.phase_end`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from gcs.evaluation.neighbours import sensing_radius
from gcs.evaluation.phase_end import PhaseEnd
from gcs.planning.orders import goals, orders_for
from gcs.planning.scenario import Command, Scenario, Wait
from gcs.station.agenda import Agenda, Item, check_commands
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
from gcs.station.observer import NullObserver, Observer
from gcs.station.operator import Operator
from gcs.station.order_stream import OrderStream
from gcs.station.pilots import Briefing, Pilots, recognise
from gcs.station.planner import Planner
from gcs.station.relay import Relay
from gcs.station.roster import Planned, Roster, StationError
from gcs.station.swarm import Swarm
from protocol.link import Link
from protocol.mavlink import VehicleId, dialect
from protocol.messages import heartbeat
from protocol.networks import Networks
from protocol.timers import Timer

__all__ = ["PhaseResult", "Station", "StationConfig", "StationError"]

OPERATOR_EVERY = 256
"""The operator's requests are taken between this many frames of a turn, too: at 1000 vehicles
a turn may handle tens of thousands (measured: requests waited 1.5 to 10 s for the turn's end)."""
ROUNDS_S = 0.05
"""The rounds over every vehicle (orders to re-send, requests to repeat) are made at most this
often (at 1000 vehicles, made every turn they took a tenth of a busy loop's time)."""


class Station:
    """The GCS on an open Link, or on the Links of several networks (vehicles known by
    swarm-wide id, `protocol.mavlink.vehicle_id`). `check` is called every turn of the loop (the
    launcher raises there when a child died); `observer` sees frames, events and scenes; `clock`
    gives monotonic seconds."""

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
        """Until when the station's silence was accounted for (`Swarm.not_listened`)."""
        self._flight: Flight | None = None
        self._flying = threading.Lock()
        """Held while the phase flown changes, and while the beacon streams its setpoints: a
        setpoint of the phase just ended must not follow the new phase's."""
        self._phase_number = 0
        briefing = Briefing(
            config.sim,
            config.seed,
            config.lockstep,
            config.slot_rate,
            self.networks,
            config.layers,
            config.ready_timeout_s,
            config.origin,
            config.fence,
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
        self.agenda = Agenda(started=not config.wait_for_operator)
        self.planner = Planner(self.roster, self.agenda, self.reported)
        self.operator = Operator(
            self.swarm, self.roster, self.pilots, self.planner, config.groups, self.tell, self.now
        )
        self.inbox = Inbox(
            self.swarm,
            self.pilots,
            self.roster,
            self.clock,
            lambda: self._flight,
            self.tell,
            self.now,
            self.operator.acknowledged,
        )
        self.orders = OrderStream(
            self.swarm, self.roster, self.pilots, config.order_period_s, self.inbox.take, self.now
        )

    @property
    def members(self) -> list[VehicleId]:
        """The swarm's vehicles by id: robot i of the plan flown is members[i]."""
        return self.roster.members

    # -- the run ------------------------------------------------------------------------------

    def run(self, scenario: Scenario) -> list[PhaseResult]:
        """Gather the vehicles, then fly every phase of the scenario with whoever is there, as
        the operator changes it (`agenda`); the link's counters are the last event."""
        check_commands(scenario)
        self.agenda.load(scenario.steps, scenario.area)
        self.roster.minimum = self.config.min_vehicles or minimum_vehicles(scenario)
        self.beacon.start()
        try:
            self._gather()
            if (problem := self.planner.outside_fence(scenario)) is not None:
                self._land(everyone=True)
                raise StationError(f"the plan leaves the fence: {problem}")
            results = []
            self.wait(lambda: not self.agenda.waiting)
            while (item := self.agenda.next_item()) is not None:
                results += self._fly_item(item)
                self.wait(lambda: not self.agenda.waiting)
            self._bring_home()
            self._land(everyone=self.agenda.land_all)
            self.wait(self.operator.answered)  # the vehicles' answers to the last commands
        finally:
            self.operator.close()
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
        self.roster.start(self.now())
        states = [self.swarm.vehicles[s].state for s in self.members]
        self._phase_number = max(state.phase for state in states)
        self.slot = self.clock.first_slot(states)

    def _bring_home(self) -> None:
        """The run is over: the vehicles flying home get there and land, and are down (within
        config.ready_timeout_s; in lockstep, whose slots are over, they land where they are)."""
        homing, began = self.roster.homing, self.now()
        if self.config.lockstep:
            for key in homing.ids():
                self.roster.land(key, "the run is over: landed on its way home", began)
        sent = [key for key in homing.sent if not self.swarm.vehicles[key].lost]

        def down() -> bool:
            if self.now() - began > self.config.ready_timeout_s:
                return True
            return not homing.ids() and all(map(self.pilots.landed, sent))

        self.wait(down)

    def _land(self, everyone: bool) -> None:
        """The run is over: land the stock autopilots flying or flying home (every vehicle,
        after a return home), and wait until they are down and disarmed (or
        config.ready_timeout_s)."""
        keys = [key for key in self.roster.moving() if everyone or key in self.pilots.adopted]
        if not keys:
            return
        began, timeout = self.now(), self.config.ready_timeout_s
        self.pilots.land(keys, began)  # the others keep the last phase's orders meanwhile
        self.wait(lambda: self.now() - began > timeout or all(map(self.pilots.landed, keys)))
        landed = [key for key in keys if not self.swarm.vehicles[key].armed]
        self.tell(Landed(landed, [k for k in keys if k not in landed], self.now() - began))

    def reported(self) -> np.ndarray:
        """The members' positions as they report them."""
        return self.swarm.positions(self.members)

    def _fly_item(self, item: Item) -> list[PhaseResult]:
        """Fly one conversion (or the return home); when vehicles are lost or admitted, its
        phases not yet flown are planned again for the new swarm (the current one first, unless
        the policy leaves a hole). The operator's commands may end it early. A command the
        scenario gives is the operator's; a wait, the swarm as it is."""
        if isinstance(item, Command):
            self.operator.give(item.request, "scenario", self.now())
            return []
        if isinstance(item, Wait):
            until = self.now() + item.seconds
            self.wait(lambda: self.now() >= until or self.agenda.interrupted is not None)
            return []
        results: list[PhaseResult] = []
        done: set[str] = set()
        leader = self.planner.leader(item)
        phases = self.planner.phases(item, leader, done)
        planned = next(phases, None)
        while planned is not None:
            result = self._fly(planned)
            results.append(result)
            if not result.interrupted:
                done.add(planned.phase.kind)
            if self.agenda.interrupted == "abort":
                break  # the swarm is not planned for again: it may be too small to fly
            flown = self._flight.orders
            changed, holed = self.roster.change(planned, result.interrupted, flown)
            if self.agenda.interrupted:
                break
            if changed:
                phases = self.planner.phases(item, leader, done)
            planned = holed or next(phases, None)
        return results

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
        while not end.ended and not self._interrupting():
            # Late, the slot ends a period from now: a station behind real time must not burst.
            next_slot_s = max(next_slot_s + self.clock.period, self.now())
            end = end.after(self.clock.slot(flight, next_slot_s), self.reported())
        interrupted = self._interrupting()
        final = self.reported()
        reached = end.reached and not interrupted
        report = flight.tally.report(
            phase.name, phase.estimated_cost, final, goals(orders, final), end.slots, reached
        )
        result = PhaseResult(report, self.now() - began, len(self.members), interrupted)
        self.tell(PhaseFinished(flight.number, result))
        return result

    def _interrupting(self) -> bool:
        """Whether the phase flown ends now: the swarm changed, or the operator said so."""
        return self.roster.interrupting() or self.agenda.interrupted is not None

    def observe_slot(self, flight: Flight) -> None:
        """The slot's positions: who gets whose state, tally and scene (the vehicles flying
        home in it, their homes their goals)."""
        positions = self.reported()
        index, present = self.route(flight, positions)
        flight.tally.observe(positions, index, present, self.config.sim.collision_distance)
        shown, aims, slots, references = flight.scene(positions)
        for key, home in self.roster.homing.goals().items():
            shown[key], aims[key] = self.swarm.vehicles[key].position, home
        altitudes = {key: self.swarm.vehicles[key].altitude or 0.0 for key in shown}
        self.observer.scene(time.time(), shown, aims, slots, references, altitudes)

    def route(self, flight: Flight, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`Relay.route` of the members at these positions and the vehicles flying home."""
        homing = self.roster.homing.ids()
        at = self.swarm.positions(homing)
        return self.relay.route(flight.members, flight.orders, positions, homing, at)

    # -- the loop -----------------------------------------------------------------------------

    def wait(self, done: Callable[[], bool]) -> None:
        while not done():
            self.service(POLL_S)

    def service(self, timeout: float) -> None:
        """One turn: receive what is there (waiting up to timeout), then the periodic work.
        Relays are held back while a batch of frames is handled and leave together (one
        datagram per receiver, `Link.flush`), before and after the turn. A vehicle's silence is
        judged on the time the station listened (`Swarm.not_listened`)."""
        self.networks.flush()
        wait, began = max(timeout, 0.0), self.now()
        self.swarm.not_listened(began - self._listened_s)
        received = self.networks.poll(wait)
        polled = self.now()
        self.swarm.not_listened(polled - began - wait)  # a poll that overran: the process stalled
        for i, frame in enumerate(received, 1):
            self.inbox.frame(frame)
            if i % OPERATOR_EVERY == 0:  # a busy turn must not keep the operator waiting
                self.operator.service(self.now())
        self.networks.flush()
        now = self._listened_s = self.now()
        self.swarm.not_listened(now - polled)
        self.roster.find_lost(now)
        self._recognise(now)
        self.inbox.take(self.pilots.service(now))
        self.operator.service(now)
        self.roster.leave_out_unfit(now)
        self.roster.tell_waiting(now)
        self.roster.admit(now)
        if self._rounds.due(now, ROUNDS_S):
            self._ask_vehicles(now)
            self._stream_orders()
        self.clock.turn(now)
        self._check()

    def _recognise(self, now: float) -> None:
        """Every vehicle found to be of a kind goes to its pilot."""
        for vehicle in recognise(self.swarm, now):
            self.tell(VehicleKindFound(vehicle.id, vehicle.kind, vehicle.reported))
            self.inbox.take(self.pilots.adopt(vehicle, now))

    def _ask_vehicles(self, now: float) -> None:
        """Bring to flight the vehicles that will fly or may join; one not armed yet that fails
        its pre-flight checks is left out instead (`Roster.preflight_problem`)."""
        for key in self.roster.wanted() + self.roster.candidates(now):
            vehicle = self.swarm.vehicles[key]
            problem = None if vehicle.armed else self.roster.preflight_problem(vehicle, now)
            if problem is None:
                self.pilots.of(key).ask(vehicle, now)
            else:
                self.roster.leave(key, problem, now)

    def _stream_orders(self) -> None:
        if self._flight is not None:
            self.orders.send(self._flight)
        self.orders.send_home()

    def _keep_setpoints(self) -> None:
        """On the beacon's thread, while the phase flown stays the same."""
        with self._flying:
            if self._flight is not None:
                self.orders.keep_setpoints(self._flight)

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
