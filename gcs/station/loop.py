"""The ground station process: discovers the vehicles, plans every phase of a scenario from the
positions they report, sends the orders, relays each vehicle's FORMATION_STATE to the vehicles
that sense it, and tallies each phase's figures.

Vehicles come and go: a flying vehicle lost (silent for lost_after_s) ends the phase being
flown, which is planned again for the vehicles left (or flown on with its slot empty, or the run
ends: `LossPolicy`); a vehicle that joins or comes back is admitted after admit_after_s of steady
frames with a fresh state, and included by the next plan.

Two clocks. Lockstep: the station ticks slot k (FORMATION_TICK) once every vehicle has reported
its decision for slot k - 1 and those states are relayed, so the processes follow the batch
simulator's arithmetic exactly. Real time: vehicles decide on their own clocks, the station
relays each state as it arrives and samples the swarm at the slot rate.
"""

from __future__ import annotations

import dataclasses
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcs.evaluation.neighbours import neighbours, sensing_radius
from gcs.evaluation.report import PhaseReport, PhaseTally, SimParams
from gcs.planning import formations
from gcs.planning.formations import Formation
from gcs.planning.orders import Orders, goals, orders_for
from gcs.planning.plan import Phase, approached
from gcs.planning.scenario import Scenario, Step, phases_of
from gcs.station.hosted import Host, HostedMessage
from gcs.station.membership import (
    ADMIT_AFTER_S,
    LossPolicy,
    leader_of,
    minimum_vehicles,
)
from gcs.station.messages import acknowledged, is_follow, order_messages
from gcs.station.observer import EventKind, NullObserver, Observer
from gcs.station.roster import Roster, StationError
from gcs.station.swarm import STOCK_AUTOPILOTS, Swarm, Tracked, VehicleKind, is_pending
from protocol.geodetic import DEFAULT_ORIGIN, Origin
from protocol.link import Link, Received
from protocol.mavlink import (
    DEFAULT_SLOT_RATE,
    HEARTBEAT_PERIOD_S,
    LOST_AFTER_S,
    VEHICLE_COMPID,
    MAVLinkMessage,
    dialect,
    network_of,
    vehicle_id,
)
from protocol.messages import heartbeat
from protocol.networks import Networks
from protocol.timers import Timer

ORDER_PERIOD_S = 0.4
"""Orders are re-sent this often: setpoints streamed above 2 Hz, FORMATION_FOLLOW until
acknowledged."""
REQUEST_PERIOD_S = 1.0
"""Arming and state requests to a vehicle that has not answered are repeated this often."""
POLL_S = 0.05
ROUNDS_S = 0.05
"""The rounds over every vehicle (orders to re-send, requests to repeat) are made at most this
often: at 1000 vehicles, on every turn of a busy loop they took a tenth of its time."""


@dataclass(frozen=True)
class StationConfig:
    """vehicles: how many fly (the lowest system ids heard); wait_s: stop gathering them after
    this long and fly with those ready if they are at least min_vehicles, else give up (None:
    wait forever); retry_s: lockstep re-sends a tick this often to a vehicle whose answer is
    missing; on_loss: what a lost flying vehicle does to the run; min_vehicles: fewer ready or
    left ends the run (None: the smallest swarm every formation of the scenario allows);
    admit_after_s: steady time before a vehicle that joins or comes back is admitted; origin:
    the geodetic point of the local plane it plans in (GLOBAL_POSITION_INT is converted around
    it); seed: the run's, for the sensing noise of the vehicles whose rule it hosts."""

    vehicles: int
    sim: SimParams = field(default_factory=SimParams)
    lockstep: bool = False
    slot_rate: float = DEFAULT_SLOT_RATE
    lost_after_s: float = LOST_AFTER_S
    wait_s: float | None = None
    retry_s: float = 0.25
    on_loss: LossPolicy = LossPolicy.REPLAN
    min_vehicles: int | None = None
    admit_after_s: float = ADMIT_AFTER_S
    origin: Origin = DEFAULT_ORIGIN
    seed: int = 0


@dataclass(frozen=True)
class PhaseResult:
    """vehicles: how many flew it; interrupted: it ended early because vehicles were lost or
    admitted (it was planned again for the new swarm)."""

    report: PhaseReport
    wall_s: float
    vehicles: int
    interrupted: bool = False

    def as_dict(self) -> dict:
        return {
            "name": self.report.name,
            "wall_s": self.wall_s,
            "vehicles": self.vehicles,
            "interrupted": self.interrupted,
        } | self.report.as_dict()


@dataclass
class _Flight:
    """The phase being flown."""

    number: int
    phase: Phase
    orders: Orders
    messages: list[MAVLinkMessage]
    tally: PhaseTally
    sent_s: list[float]
    counted: dict[int, int]
    """The last slot whose move was added to the tally, by system id: moves decided before the
    phase began (or repeated answers) are not the phase's."""


class Station:
    """The GCS on an open Link, or on the Links of several networks (vehicles known by
    swarm-wide id, `protocol.mavlink.vehicle_id`). `check` is called on every turn of the loop
    (the launcher raises there when a child died); `observer` sees frames, events and scenes."""

    def __init__(
        self,
        link: Link | Networks,
        config: StationConfig,
        observer: Observer | None = None,
        check: Callable[[], None] = lambda: None,
    ) -> None:
        self.networks = link if isinstance(link, Networks) else Networks([link])
        self.config = config
        self.observer = observer or NullObserver()
        self.networks.set_frame_hook(self.observer.frame)
        self.swarm = Swarm(config.origin)
        self.refused: Counter[str] = Counter()
        self.slot = 0
        self._check = check
        self._clock = time.monotonic
        self._radius = sensing_radius(config.sim.rule)
        self._heartbeat = Timer(self._clock())
        self._rounds = Timer(self._clock())
        self._asked: dict[int, float] = {}
        self._flight: _Flight | None = None
        self._phase_number = 0
        self._receivers: dict[int, list[int]] = {}
        self._tick: MAVLinkMessage | None = None
        self._tick_sent_s = 0.0
        self._scenario: Scenario | None = None
        self.host = Host(
            config.sim,
            config.seed,
            config.lockstep,
            config.slot_rate,
            lambda key, msg: self.networks.send(msg, key),
            self.networks.links[0].signing_key,
        )
        self.roster = Roster(config, self.swarm, self.host, self._event, self._clock)

    @property
    def members(self) -> list[int]:
        """The swarm's vehicles by id: robot i of the plan flown is members[i]."""
        return self.roster.members

    @property
    def left_out(self) -> dict[int, str]:
        """Stock autopilots that refused arming or their mode (or never answered), and why."""
        return self.roster.left_out

    # -- the run ------------------------------------------------------------------------------

    def run(self, scenario: Scenario) -> list[PhaseResult]:
        """Gather the vehicles, then fly every phase of the scenario with whoever is there; the
        link's counters are the last event."""
        self._scenario = scenario
        self.roster.minimum = self.config.min_vehicles or minimum_vehicles(scenario)
        try:
            self._gather()
            results = []
            for step in scenario.steps:
                results += self._fly_step(step)
        finally:
            self._flight = None
            self._event(EventKind.LINK_SUMMARY, self.summary())
        return results

    def _gather(self) -> None:
        """Wait for config.vehicles vehicles, armed and each with a reported state (after wait_s,
        for at least the minimum). A GCS that takes over a swarm numbers its phases on from the
        newest phase a vehicle reports."""
        n, began = self.config.vehicles, self._clock()

        def ready() -> bool:
            count = len(self._ready())
            if count == n:
                return True
            if self.config.wait_s is not None and self._clock() - began > self.config.wait_s:
                if count >= self.roster.minimum:
                    return True
                raise StationError(
                    f"{count} of {n} vehicles ready after {self.config.wait_s:g} s of waiting"
                )
            return False

        self._wait(ready)
        self.roster.members = self._ready()
        states = [self.swarm.vehicles[s].state for s in self.members]
        self._phase_number = max(state.phase for state in states)
        if self.config.lockstep:
            self.slot = max(s.slot + (0 if is_pending(s) else 1) for s in states)

    def _ready(self) -> list[int]:
        vehicles = self.swarm.vehicles
        return [
            s
            for s in self.roster.wanted()
            if vehicles[s].armed
            and vehicles[s].state is not None
            and (s not in self.host or self.host.ready(s))
        ]

    def _reported(self) -> np.ndarray:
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
            result = self._fly(*planned)
            results.append(result)
            if not result.interrupted:
                done.add(planned[0].kind)
            flown = self._flight.orders
            changed, holed = self.roster.change(planned, result.interrupted, flown)
            if changed:
                phases = self._phases(step, leader, done)
            planned = holed or next(phases, None)
        return results

    def _phases(self, step: Step, leader: int | None, done: set[str]):
        """The step's phases not done yet, planned for the swarm as it is when the first is
        asked for; the operator's leader (a vehicle id) leads while it flies."""
        formation = formations.make(step.formation, len(self.members), self._scenario.area)
        index = self.roster.robot.get(leader)
        for phase in phases_of(dataclasses.replace(step, leader=index), formation, self._reported):
            if phase.kind not in done:
                yield phase, formation, None

    def _fly(self, phase: Phase, formation: Formation, orders: Orders | None) -> PhaseResult:
        began, sim = self._clock(), self.config.sim
        if orders is None:
            orders = orders_for(phase, formation, self._reported())
        self._phase_number += 1
        messages = order_messages(phase, orders, self.members, self._phase_number)
        states = [self.swarm.vehicles[s].state for s in self.members]
        flight = _Flight(
            self._phase_number,
            phase,
            orders,
            messages,
            PhaseTally.start(len(self.members)),
            [-np.inf] * len(messages),
            {
                s: state.slot - 1 if is_pending(state) else state.slot
                for s, state in zip(self.members, states, strict=True)
            },
        )
        self._flight = flight
        self._event(EventKind.PLAN_COMPUTED, self._plan_data(flight))
        self._stream_orders()
        started = {"phase": flight.number, "name": phase.name, "slot": self.slot}
        self._event(EventKind.PHASE_STARTED, started | {"vehicles": len(self.members)})
        if self.config.lockstep:
            self._wait(self._all_acknowledged)
        else:
            self._route(flight, self._reported())
        calm = slots = 0
        fly_slot = self._lockstep_slot if self.config.lockstep else self._realtime_slot
        next_slot_s = self._clock()
        while slots < sim.max_slots and calm < sim.hold and not self.roster.interrupting():
            next_slot_s += 1.0 / self.config.slot_rate
            settled = fly_slot(flight, next_slot_s)
            there = approached(phase, self._reported(), sim.rule.ring_width)
            calm = calm + 1 if settled or there else 0
            slots += 1
        interrupted = self.roster.interrupting()
        final = self._reported()
        reached = calm >= sim.hold and not interrupted
        report = flight.tally.report(
            phase.name, phase.estimated_cost, final, goals(orders, final), slots, reached
        )
        result = PhaseResult(report, self._clock() - began, len(self.members), interrupted)
        self._event(EventKind.PHASE_FINISHED, {"phase": flight.number} | result.as_dict())
        return result

    def _plan_data(self, flight: _Flight) -> dict:
        arrangement = flight.phase.arrangement
        leader = leader_of(flight.phase, flight.orders)
        center = None if arrangement is None else arrangement.center
        return {
            "phase": flight.number,
            "name": flight.phase.name,
            "kind": flight.phase.kind,
            "estimated_cost": float(flight.phase.estimated_cost),
            "leader": None if leader is None else self.members[leader],
            "center": None if center is None else [float(v) for v in center],
            "goals": {
                s: [float(v) for v in g]
                for s, g in zip(self.members, flight.phase.goals, strict=True)
            },
        }

    def _all_acknowledged(self) -> bool:
        vehicles = self.swarm.vehicles
        return all(acknowledged(vehicles[s], m) for s, m in self._orders())

    def _orders(self) -> list[tuple[int, MAVLinkMessage]]:
        """Each flying vehicle's order for the phase."""
        pairs = zip(self.members, self._flight.messages, strict=True)
        return [(s, m) for s, m in pairs if s not in self.roster.lost]

    def _observe_slot(self, flight: _Flight) -> None:
        """The slot's positions: who gets whose state, tally and scene."""
        positions = self._reported()
        index, present = self._route(flight, positions)
        flight.tally.observe(positions, index, present, self.config.sim.collision_distance)
        self._scene(flight, positions)

    def _route(self, flight: _Flight, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Who gets whose states: its neighbours (it is theirs) and its followers."""
        index, present = neighbours(positions, self._radius)
        followers: dict[int, list[int]] = {}
        for i, reference in enumerate(flight.orders.reference):
            if reference >= 0:
                followers.setdefault(int(reference), []).append(i)
        self._receivers = {
            key: [self.members[i] for i in {*index[j][present[j]], *followers.get(j, ())}]
            for j, key in enumerate(self.members)
        }
        return index, present

    def _lockstep_slot(self, flight: _Flight, _: float) -> bool:
        """Relay every state to its receivers, tick, wait for every decision."""
        self._observe_slot(flight)
        vehicles = self.swarm.vehicles
        for key in self.members:
            self._relay(key, vehicles[key].state)
        slot = self.slot
        self._tick = dialect.MAVLink_formation_tick_message(slot, flight.number)
        self.networks.broadcast(self._tick, exclude=self._outsiders() | set(self.host.vehicles))
        self._tick_sent_s = now = self._clock()
        hosted = self._hosted_flying()
        for key in hosted:
            self.host.deliver(key, self._tick, now)
        self.host.decide(hosted, now, {})
        self._wait(lambda: all(vehicles[s].decided(slot) for s in self.roster.flying()))
        self._tick = None
        self.slot += 1
        return all(vehicles[s].settled() for s in self.roster.flying())

    def _realtime_slot(self, flight: _Flight, until_s: float) -> bool:
        """Let the vehicles run until the slot's end, then sample the swarm."""
        while self._clock() < until_s and not self.roster.interrupting():
            self._service(min(until_s - self._clock(), POLL_S))
        if self.roster.interrupting():
            return False
        self._observe_slot(flight)
        self.slot += 1
        hosted = self._hosted_flying()
        self._take_hosted(self.host.decide(hosted, self._clock(), self._telemetry()))
        vehicles = self.swarm.vehicles
        return all(
            acknowledged(vehicles[s], m) and vehicles[s].settled() for s, m in self._orders()
        )

    def _outsiders(self) -> set[int]:
        return self.networks.peers - set(self.members)

    # -- the loop -----------------------------------------------------------------------------

    def _wait(self, done: Callable[[], bool]) -> None:
        while not done():
            self._service(POLL_S)

    def _service(self, timeout: float) -> None:
        """One turn: receive what is there (waiting up to timeout), then the periodic work.
        Relays are held back while a batch of frames is handled and leave together (one
        datagram per receiver, `Link.flush`), before and after the turn."""
        self.networks.flush()
        for received in self.networks.poll(max(timeout, 0.0)):
            self._on_frame(received)
        self.networks.flush()
        now = self._clock()
        if self._heartbeat.due(now, HEARTBEAT_PERIOD_S):
            self.networks.broadcast(heartbeat(dialect.MAV_TYPE_GCS))
        self.roster.find_lost(now)
        self._classify(now)
        self._take_hosted(self.host.service(now, self.swarm.vehicles))
        self.roster.leave_out_refused(now)
        self.roster.admit(now)
        if self._rounds.due(now, ROUNDS_S):
            self._ask_vehicles(now)
            self._stream_orders()
        self._repeat_tick(now)
        self._check()

    def _classify(self, now: float) -> None:
        """Host the rule of every vehicle found to be a stock autopilot."""
        for vehicle in self.swarm.new_kinds(now):
            data = {"vehicle": vehicle.id, "kind": vehicle.kind, "position": vehicle.reported}
            self._event(EventKind.VEHICLE_KIND, data)
            self._take_hosted(self.host.add(vehicle, now))

    def _hosted_flying(self) -> list[int]:
        return [s for s in self.roster.flying() if s in self.host]

    def _telemetry(self) -> dict[int, tuple[float, float]]:
        """Where the hosted vehicles report being."""
        vehicles = self.swarm.vehicles
        return {s: vehicles[s].reported for s in self.host.vehicles if vehicles[s].reported}

    def _take_hosted(self, messages: list[HostedMessage]) -> None:
        """Messages of the hosted vehicles' models, taken as if the vehicles had sent them."""
        for key, msg in messages:
            vehicle = self.swarm.hosted(key, msg)
            if msg.get_type() == "FORMATION_STATE":
                self._on_state(vehicle, msg)

    def _on_frame(self, received: Received) -> None:
        msg = received.msg
        news, vehicle = self.swarm.heard(msg, self._clock(), received.network)
        if news == "found":
            self._event(
                EventKind.VEHICLE_FOUND, {"vehicle": vehicle.id, "address": list(received.peer)}
            )
        elif news is not None:
            self._refuse(f"{msg.get_type()} {news}", msg, received.network)
            return
        if vehicle is None:
            return
        if msg.get_type() == "STATUSTEXT":
            text = {"vehicle": vehicle.id, "severity": msg.severity, "text": msg.text}
            self._event(EventKind.VEHICLE_STATUS, text)
        elif msg.get_type() == "COMMAND_ACK" and vehicle.id in self.host:
            self.host.acknowledged(vehicle.id, msg, self._clock())
        elif msg.get_type() == "FORMATION_STATE":
            self._on_state(vehicle, msg)

    def _on_state(self, vehicle: Tracked, msg: MAVLinkMessage) -> None:
        """A vehicle's FORMATION_STATE (or a hosted one's): counted, relayed in real time."""
        if vehicle.id not in self.roster.robot and self.members:
            if self.roster.room() <= 0:
                self._refuse("state from a vehicle outside the swarm", msg, vehicle.network)
            return
        self._count_move(vehicle, msg)
        if not self.config.lockstep:
            self._relay(vehicle.id, msg)

    def _relay(self, sender: int, state: MAVLinkMessage) -> None:
        """A vehicle's state to the vehicles that get it: on the links, or to hosted models."""
        receivers = self._receivers.get(sender, [])
        now = self._clock()
        for key in receivers:
            if key in self.host:
                self.host.deliver(key, state, now)
        others = [k for k in receivers if k not in self.host]
        if others:
            network = network_of(sender)[0]
            self.networks.forward(state, network=network, vehicles=others, hold=True)

    def _count_move(self, vehicle: Tracked, msg: MAVLinkMessage) -> None:
        flight = self._flight
        if flight is None or is_pending(msg):
            return
        if msg.slot <= flight.counted[vehicle.id]:
            return
        flight.counted[vehicle.id] = msg.slot
        robot = self.roster.robot[vehicle.id]
        flight.tally.moved(robot, float(np.hypot(msg.next_x - msg.x, msg.next_y - msg.y)))

    def _ask_vehicles(self, now: float) -> None:
        """Arm the vehicles that will fly or may join; ask for a state from those that sent none
        yet."""
        for key in self.roster.wanted() + self.roster.candidates(now):
            vehicle = self.swarm.vehicles[key]
            answered = vehicle.armed and vehicle.state is not None
            if answered or now - self._asked.get(key, -np.inf) < REQUEST_PERIOD_S:
                continue
            if key in self.host:
                continue
            self._asked[key] = now
            if not vehicle.armed and not _maybe_stock(vehicle):
                self._command(vehicle, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if vehicle.state is None:
                state_id = dialect.MAVLINK_MSG_ID_FORMATION_STATE
                self._command(vehicle, dialect.MAV_CMD_REQUEST_MESSAGE, float(state_id))

    def _command(self, vehicle: Tracked, command: int, param1: float) -> None:
        msg = dialect.MAVLink_command_long_message(
            vehicle.sysid, VEHICLE_COMPID, command, 0, param1, 0, 0, 0, 0, 0, 0
        )
        self.networks.send(msg, vehicle.id)

    def _stream_orders(self) -> None:
        """Setpoints every ORDER_PERIOD_S; FORMATION_FOLLOW until acknowledged, and again to a
        vehicle holding in its failsafe (its next order resumes it)."""
        flight, now = self._flight, self._clock()
        if flight is None:
            return
        for i, (key, order) in enumerate(zip(self.members, flight.messages, strict=True)):
            if key in self.roster.lost or now - flight.sent_s[i] < ORDER_PERIOD_S:
                continue
            vehicle = self.swarm.vehicles[key]
            if is_follow(order) and acknowledged(vehicle, order) and not vehicle.holding():
                continue
            if key in self.host:
                self._take_hosted(self.host.deliver(key, order, now))
            else:
                self.networks.send(order, key)
            flight.sent_s[i] = now

    def _repeat_tick(self, now: float) -> None:
        """Lockstep: re-send the tick to the vehicles whose decision has not come."""
        if self._tick is None or now - self._tick_sent_s < self.config.retry_s:
            return
        self._tick_sent_s = now
        for key in self.roster.flying():
            if key in self.host:
                continue
            if not self.swarm.vehicles[key].decided(self._tick.slot):
                self.networks.send(self._tick, key)

    # -- observer -----------------------------------------------------------------------------

    def _event(self, kind: EventKind, data: dict) -> None:
        self.observer.event(time.time(), kind, data)

    def _refuse(self, reason: str, msg: MAVLinkMessage, network: int) -> None:
        self.refused[reason] += 1
        sender = vehicle_id(network, msg.get_srcSystem())
        self._event(EventKind.REFUSED_INPUT, {"reason": reason, "vehicle": sender})

    def _scene(self, flight: _Flight, positions: np.ndarray) -> None:
        current = goals(flight.orders, positions)
        references = {
            self.members[i]: self.members[r]
            for i, r in enumerate(flight.orders.reference)
            if r >= 0
        }
        self.observer.scene(
            time.time(),
            {s: (float(p[0]), float(p[1])) for s, p in zip(self.members, positions, strict=True)},
            {s: (float(g[0]), float(g[1])) for s, g in zip(self.members, current, strict=True)},
            [(float(x), float(y)) for x, y in flight.phase.goals],
            references,
        )

    def summary(self) -> dict:
        """Link counters, refusals, and frames missing from each vehicle's sequence numbers."""
        missing = {s: v.missing_frames for s, v in self.swarm.vehicles.items()}
        return self.networks.summary() | {
            "refused": dict(self.refused),
            "missing_frames": sum(missing.values()),
        }


def _maybe_stock(vehicle: Tracked) -> bool:
    """A stock autopilot's heartbeat and no state yet: the station arms it only once it knows
    (`gcs.station.hosted.Handshake`), so that its COMMAND_ACK is checked."""
    return vehicle.autopilot in STOCK_AUTOPILOTS and vehicle.kind != VehicleKind.OWN_RULE
