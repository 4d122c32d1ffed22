"""The ground station process: discovers the vehicles, plans every phase of a scenario from the
positions they report, sends the orders, relays each vehicle's FORMATION_STATE to the vehicles
that sense it, and tallies each phase's figures.

Two clocks. Lockstep: the station ticks slot k (FORMATION_TICK) once every vehicle has reported
its decision for slot k - 1 and those states are relayed, so the processes follow the batch
simulator's arithmetic exactly. Real time: vehicles decide on their own clocks, the station
relays each state as it arrives and samples the swarm at the slot rate.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from gcs.formations import Formation
from gcs.neighbours import neighbours, sensing_radius
from gcs.orders import Orders, goals, orders_for
from gcs.plan import Phase
from gcs.report import PhaseReport, PhaseTally, SimParams
from gcs.scenario import Scenario, phases_of
from gcs.station.messages import acknowledged, is_follow, order_messages
from gcs.station.observer import EventKind, NullObserver, Observer
from gcs.station.swarm import Swarm, Tracked, is_pending
from protocol.link import Link, Received
from protocol.mavlink import (
    DEFAULT_SLOT_RATE,
    HEARTBEAT_PERIOD_S,
    LOST_AFTER_S,
    VEHICLE_COMPID,
    MAVLinkMessage,
    dialect,
)
from protocol.messages import heartbeat
from protocol.timers import Timer

ORDER_PERIOD_S = 0.4
"""Orders are re-sent this often: setpoints streamed above 2 Hz, FORMATION_FOLLOW until
acknowledged."""
REQUEST_PERIOD_S = 1.0
"""Arming and state requests to a vehicle that has not answered are repeated this often."""
POLL_S = 0.05


class StationError(Exception):
    """The run cannot go on: a vehicle was lost, or not enough vehicles came."""


@dataclass(frozen=True)
class StationConfig:
    """vehicles: how many fly (the lowest system ids heard); wait_s: give up gathering them
    after this long (None: wait forever); retry_s: lockstep re-sends a tick this often to a
    vehicle whose answer is missing."""

    vehicles: int
    sim: SimParams = field(default_factory=SimParams)
    lockstep: bool = False
    slot_rate: float = DEFAULT_SLOT_RATE
    lost_after_s: float = LOST_AFTER_S
    wait_s: float | None = None
    retry_s: float = 0.25


@dataclass(frozen=True)
class PhaseResult:
    report: PhaseReport
    wall_s: float

    def as_dict(self) -> dict:
        return {"name": self.report.name, "wall_s": self.wall_s} | self.report.as_dict()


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
    """The GCS on an open Link. `check` is called on every turn of the loop (the launcher
    raises there when a child died); `observer` sees frames, events and scenes."""

    def __init__(
        self,
        link: Link,
        config: StationConfig,
        observer: Observer | None = None,
        check: Callable[[], None] = lambda: None,
    ) -> None:
        self.link = link
        self.config = config
        self.observer = observer or NullObserver()
        link.on_frame = self.observer.frame
        self.swarm = Swarm()
        self.sysids: list[int] = []
        self.refused: Counter[str] = Counter()
        self.slot = 0
        self._check = check
        self._clock = time.monotonic
        self._radius = sensing_radius(config.sim.rule)
        self._heartbeat = Timer(self._clock())
        self._asked: dict[int, float] = {}
        self._flight: _Flight | None = None
        self._phase_number = 0
        self._receivers: dict[int, list[int]] = {}
        self._tick: MAVLinkMessage | None = None
        self._tick_sent_s = 0.0

    # -- the run ------------------------------------------------------------------------------

    def run(self, scenario: Scenario) -> list[PhaseResult]:
        """Gather the vehicles, then fly every phase of the scenario."""
        self._gather()
        results = []
        for step in scenario.steps:
            formation = scenario.formation(step)
            for phase in phases_of(step, formation, self._reported):
                results.append(self._fly(phase, formation))
        self._flight = None
        return results

    def _gather(self) -> None:
        """Wait for config.vehicles vehicles, armed and each with a reported state."""
        n, began = self.config.vehicles, self._clock()

        def ready() -> bool:
            vehicles = [self.swarm.vehicles[s] for s in self._wanted()]
            count = sum(1 for v in vehicles if v.armed and v.state is not None)
            if count == n:
                return True
            if self.config.wait_s is not None and self._clock() - began > self.config.wait_s:
                raise StationError(
                    f"{count} of {n} vehicles ready after {self.config.wait_s:g} s of waiting"
                )
            return False

        self._wait(ready)
        self.sysids = self._wanted()
        if self.config.lockstep:
            states = [self.swarm.vehicles[s].state for s in self.sysids]
            self.slot = max(s.slot + (0 if is_pending(s) else 1) for s in states)

    def _wanted(self) -> list[int]:
        return self.sysids or self.swarm.present()[: self.config.vehicles]

    def _reported(self) -> np.ndarray:
        return self.swarm.positions(self.sysids)

    def _fly(self, phase: Phase, formation: Formation) -> PhaseResult:
        began, sim = self._clock(), self.config.sim
        orders = orders_for(phase, formation, self._reported())
        self._phase_number += 1
        messages = order_messages(phase, orders, self.sysids, self._phase_number)
        states = [self.swarm.vehicles[s].state for s in self.sysids]
        flight = _Flight(
            self._phase_number,
            phase,
            orders,
            messages,
            PhaseTally.start(len(self.sysids)),
            [-np.inf] * len(messages),
            {
                s: state.slot - 1 if is_pending(state) else state.slot
                for s, state in zip(self.sysids, states, strict=True)
            },
        )
        self._flight = flight
        self._event(EventKind.PLAN_COMPUTED, self._plan_data(flight))
        self._stream_orders()
        started = {"phase": flight.number, "name": phase.name, "slot": self.slot}
        self._event(EventKind.PHASE_STARTED, started)
        if self.config.lockstep:
            self._wait(self._all_acknowledged)
        else:
            self._route(flight, self._reported())
        calm = slots = 0
        fly_slot = self._lockstep_slot if self.config.lockstep else self._realtime_slot
        next_slot_s = self._clock()
        while slots < sim.max_slots and calm < sim.hold:
            next_slot_s += 1.0 / self.config.slot_rate
            calm = calm + 1 if fly_slot(flight, next_slot_s) else 0
            slots += 1
        final = self._reported()
        report = flight.tally.report(
            phase.name, phase.estimated_cost, final, goals(orders, final), slots, calm >= sim.hold
        )
        result = PhaseResult(report, self._clock() - began)
        self._event(EventKind.PHASE_FINISHED, {"phase": flight.number} | result.as_dict())
        return result

    def _plan_data(self, flight: _Flight) -> dict:
        arrangement = flight.phase.arrangement
        leader = None if arrangement is None else arrangement.leader
        center = None if arrangement is None else arrangement.center
        return {
            "phase": flight.number,
            "name": flight.phase.name,
            "kind": flight.phase.kind,
            "estimated_cost": float(flight.phase.estimated_cost),
            "leader": None if leader is None else self.sysids[leader],
            "center": None if center is None else [float(v) for v in center],
            "goals": {
                s: [float(v) for v in g]
                for s, g in zip(self.sysids, flight.phase.goals, strict=True)
            },
        }

    def _all_acknowledged(self) -> bool:
        flight = self._flight
        vehicles = self.swarm.vehicles
        return all(
            acknowledged(vehicles[s], m) for s, m in zip(self.sysids, flight.messages, strict=True)
        )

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
            sysid: [self.sysids[i] for i in {*index[j][present[j]], *followers.get(j, ())}]
            for j, sysid in enumerate(self.sysids)
        }
        return index, present

    def _lockstep_slot(self, flight: _Flight, _: float) -> bool:
        """Relay every state to its receivers, tick, wait for every decision."""
        self._observe_slot(flight)
        vehicles = self.swarm.vehicles
        for sysid in self.sysids:
            if self._receivers[sysid]:
                self.link.forward(vehicles[sysid].state, sysids=self._receivers[sysid])
        slot = self.slot
        self._tick = dialect.MAVLink_formation_tick_message(slot, flight.number)
        self.link.broadcast(self._tick, exclude=self._outsiders())
        self._tick_sent_s = self._clock()
        self._wait(lambda: all(vehicles[s].decided(slot) for s in self.sysids))
        self._tick = None
        self.slot += 1
        return all(vehicles[s].settled() for s in self.sysids)

    def _realtime_slot(self, flight: _Flight, until_s: float) -> bool:
        """Let the vehicles run until the slot's end, then sample the swarm."""
        while self._clock() < until_s:
            self._service(min(until_s - self._clock(), POLL_S))
        self._observe_slot(flight)
        self.slot += 1
        vehicles = self.swarm.vehicles
        return all(
            acknowledged(vehicles[s], m) and vehicles[s].settled()
            for s, m in zip(self.sysids, flight.messages, strict=True)
        )

    def _outsiders(self) -> set[int]:
        return set(self.link.peers) - set(self.sysids)

    # -- the loop -----------------------------------------------------------------------------

    def _wait(self, done: Callable[[], bool]) -> None:
        while not done():
            self._service(POLL_S)

    def _service(self, timeout: float) -> None:
        """One turn: receive what is there (waiting up to timeout), then the periodic work."""
        for received in self.link.poll(max(timeout, 0.0)):
            self._on_frame(received)
        now = self._clock()
        if self._heartbeat.due(now, HEARTBEAT_PERIOD_S):
            self.link.broadcast(heartbeat(dialect.MAV_TYPE_GCS))
        for vehicle in self.swarm.newly_lost(now, self.config.lost_after_s):
            silent = now - vehicle.heard_s
            self._event(EventKind.VEHICLE_LOST, {"sysid": vehicle.sysid, "silent_s": silent})
            if vehicle.sysid in self.sysids:
                raise StationError(f"vehicle {vehicle.sysid} lost: silent for {silent:.1f} s")
        self._ask_vehicles(now)
        self._stream_orders()
        self._repeat_tick(now)
        self._check()

    def _on_frame(self, received: Received) -> None:
        msg = received.msg
        news, vehicle = self.swarm.heard(msg, self._clock())
        if news == "found":
            self._event(
                EventKind.VEHICLE_FOUND, {"sysid": vehicle.sysid, "address": list(received.peer)}
            )
        elif news is not None:
            self._refuse(f"{msg.get_type()} {news}", msg)
            return
        if vehicle is None or msg.get_type() != "FORMATION_STATE":
            return
        if vehicle.sysid not in self.sysids and self.sysids:
            self._refuse("state from a vehicle outside the swarm", msg)
            return
        self._count_move(vehicle, msg)
        if not self.config.lockstep and self._receivers.get(vehicle.sysid):
            self.link.forward(msg, sysids=self._receivers[vehicle.sysid])

    def _count_move(self, vehicle: Tracked, msg: MAVLinkMessage) -> None:
        flight = self._flight
        if flight is None or is_pending(msg):
            return
        if msg.slot <= flight.counted[vehicle.sysid]:
            return
        flight.counted[vehicle.sysid] = msg.slot
        robot = self.sysids.index(vehicle.sysid)
        flight.tally.moved(robot, float(np.hypot(msg.next_x - msg.x, msg.next_y - msg.y)))

    def _ask_vehicles(self, now: float) -> None:
        """Arm the vehicles that will fly; ask for a state from those that sent none yet."""
        for sysid in self._wanted():
            vehicle = self.swarm.vehicles[sysid]
            answered = vehicle.armed and vehicle.state is not None
            if answered or now - self._asked.get(sysid, -np.inf) < REQUEST_PERIOD_S:
                continue
            self._asked[sysid] = now
            if not vehicle.armed:
                self._command(sysid, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if vehicle.state is None:
                state_id = dialect.MAVLINK_MSG_ID_FORMATION_STATE
                self._command(sysid, dialect.MAV_CMD_REQUEST_MESSAGE, float(state_id))

    def _command(self, sysid: int, command: int, param1: float) -> None:
        msg = dialect.MAVLink_command_long_message(
            sysid, VEHICLE_COMPID, command, 0, param1, 0, 0, 0, 0, 0, 0
        )
        self.link.send(msg, sysid=sysid)

    def _stream_orders(self) -> None:
        flight, now = self._flight, self._clock()
        if flight is None:
            return
        for i, (sysid, order) in enumerate(zip(self.sysids, flight.messages, strict=True)):
            if now - flight.sent_s[i] < ORDER_PERIOD_S:
                continue
            if is_follow(order) and acknowledged(self.swarm.vehicles[sysid], order):
                continue
            self.link.send(order, sysid=sysid)
            flight.sent_s[i] = now

    def _repeat_tick(self, now: float) -> None:
        """Lockstep: re-send the tick to the vehicles whose decision has not come."""
        if self._tick is None or now - self._tick_sent_s < self.config.retry_s:
            return
        self._tick_sent_s = now
        for sysid in self.sysids:
            if not self.swarm.vehicles[sysid].decided(self._tick.slot):
                self.link.send(self._tick, sysid=sysid)

    # -- observer -----------------------------------------------------------------------------

    def _event(self, kind: EventKind, data: dict) -> None:
        self.observer.event(time.time(), kind, data)

    def _refuse(self, reason: str, msg: MAVLinkMessage) -> None:
        self.refused[reason] += 1
        self._event(EventKind.REFUSED_INPUT, {"reason": reason, "sysid": msg.get_srcSystem()})

    def _scene(self, flight: _Flight, positions: np.ndarray) -> None:
        current = goals(flight.orders, positions)
        references = {
            self.sysids[i]: self.sysids[r] for i, r in enumerate(flight.orders.reference) if r >= 0
        }
        self.observer.scene(
            time.time(),
            {s: (float(p[0]), float(p[1])) for s, p in zip(self.sysids, positions, strict=True)},
            {s: (float(g[0]), float(g[1])) for s, g in zip(self.sysids, current, strict=True)},
            [(float(x), float(y)) for x, y in flight.phase.goals],
            references,
        )

    def summary(self) -> dict:
        """Link counters, refusals, and frames missing from each vehicle's sequence numbers."""
        missing = {s: v.missing_frames for s, v in self.swarm.vehicles.items()}
        return self.link.stats.summary() | {
            "refused": dict(self.refused),
            "missing_frames": sum(missing.values()),
        }
