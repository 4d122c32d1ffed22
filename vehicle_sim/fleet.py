"""Many simulated vehicles in one process: N `Vehicle`s (or N plain autopilots, `PlainVehicle`s),
each on a `Link` of its own (its own UDP socket, system id and MAVLink sequence numbers), so that
on the wire they are N vehicle processes, served by one loop.

The loop waits on every socket at once, keeps the clocks of `vehicle_sim.process.serve` (each
vehicle's messages once a second and at its telemetry rate; in real time one slot timer for all)
and decides the slot of every vehicle that decides with one call of the rule
(`vehicle_sim.slot_decisions.decide_together`). In lockstep the vehicles ticked decide together
once the frames that came are handled; a vehicle's frames after its tick wait for that decision,
as they would in a process of its own. Plain autopilots have no rule: each flies its step on the
one clock.
"""

from __future__ import annotations

import selectors
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TextIO

from protocol.address import SockAddr
from protocol.errors import InputError
from protocol.impair import Impairment
from protocol.link import EVERYONE, Link, Received
from protocol.mavlink import HEARTBEAT_PERIOD_S, MAVLinkMessage
from protocol.timers import Timer
from vehicle_sim.common import CommonConfig, CommonVehicle, Reply
from vehicle_sim.process import MAX_WAIT_S, open_link, report_line, until_stopped, vehicle_of
from vehicle_sim.slot_decisions import decide_together
from vehicle_sim.vehicle import Vehicle

IMPAIRED_WAIT_S = 0.005
"""While an impaired link holds datagrams back, the loop polls it at least this often."""


@dataclass(eq=False)
class Member:
    """One vehicle of the fleet on its link, with its telemetry clock."""

    vehicle: CommonVehicle
    link: Link
    telemetry: Timer
    frames: deque[Received] = field(default_factory=deque)
    """Frames read and not yet handled (those after a tick wait for its decision)."""
    answer_to: SockAddr | None = None
    """Where the tick whose decision is owed came from: the answer goes back there."""

    def broadcast(self, messages: list[MAVLinkMessage]) -> None:
        self.link.send_batch(messages, to=EVERYONE)

    def handle_until_ticked(self, clock: Callable[[], float]) -> None:
        """Hand the waiting frames to the vehicle in order, up to a tick that owes a decision."""
        while self.frames and not _owes(self.vehicle):
            frame = self.frames.popleft()
            for reply in self.vehicle.handle(frame.msg, clock()):
                self.link.send(reply, to=frame.peer)
            self.answer_to = frame.peer


class Fleet:
    """The vehicles on their links and the clocks they share: once a second and, in real time,
    the step: the slot, or a plain autopilot's control period (InputError unless all step on
    one clock: lockstep, or the same period)."""

    def __init__(
        self, vehicles: Sequence[CommonVehicle], links: Sequence[Link], now: float
    ) -> None:
        periods = {v.step_period for v in vehicles}
        if len(periods) != 1:
            raise InputError(f"a fleet keeps one clock, got slot periods {periods}")
        self.vehicles = list(vehicles)
        self.members = [
            Member(v, link, Timer(now)) for v, link in zip(vehicles, links, strict=True)
        ]
        self.beat, self.slot = Timer(now + HEARTBEAT_PERIOD_S), Timer(now + (self.period or 0.0))

    @property
    def period(self) -> float | None:
        """The slot period in real time, the first vehicle's (the station paces them all, by
        FORMATION_CLOCK); None in lockstep (a tick asks for each decision)."""
        return self.vehicles[0].step_period

    def start(self, now: float) -> None:
        for member in self.members:
            member.broadcast(member.vehicle.announce(now))

    def keep_clocks(self, now: float) -> None:
        """What is due: each vehicle's messages of the second and of its telemetry, and in real
        time every decision."""
        beat = self.beat.due(now, HEARTBEAT_PERIOD_S)
        for member in self.members:
            if beat:
                member.broadcast(member.vehicle.beat_messages(now))
            if member.telemetry.due(now, member.vehicle.telemetry_period):
                member.broadcast(member.vehicle.telemetry_messages(now))
        if self.slot.due(now, self.period):
            for member, due in zip(self.members, step_together(self.vehicles, now), strict=True):
                member.broadcast(due)

    def wait(self, now: float) -> float:
        """How long the loop may wait for frames: until the next deadline, at most MAX_WAIT_S
        (IMPAIRED_WAIT_S while an impaired link holds datagrams back)."""
        deadlines = [self.beat.next] + ([] if self.period is None else [self.slot.next])
        telemetry = [m for m in self.members if m.vehicle.telemetry_period is not None]
        deadlines += [m.telemetry.next for m in telemetry]
        wait = min(max(min(deadlines) - now, 0.0), MAX_WAIT_S)
        return min(wait, IMPAIRED_WAIT_S) if self._held() else wait

    def receive(self, ready: Sequence[Member], clock: Callable[[], float]) -> None:
        """Read the ready links (and those holding datagrams back) and hand each vehicle its
        frames in order; the decisions ticks ask for are made together, before the frames that
        came after each tick."""
        waiting = list(dict.fromkeys([*ready, *self._held()]))
        for member in waiting:
            member.frames.extend(member.link.poll(0.0))
        while waiting:
            for member in waiting:
                member.handle_until_ticked(clock)
            owing = [m for m in waiting if _owes(m.vehicle)]
            decided = decide_together([m.vehicle for m in owing], clock())
            for member, state in zip(owing, decided, strict=True):
                member.link.send(state, to=member.answer_to)
            waiting = [m for m in waiting if m.frames]

    def watch(self, now: float) -> None:
        """The failsafe's timeouts of every vehicle."""
        for member in self.members:
            member.broadcast(member.vehicle.watchdog(now))

    def _held(self) -> list[Member]:
        return [m for m in self.members if m.link.in_flight]


def step_together(vehicles: Sequence[CommonVehicle], now: float) -> list[Reply]:
    """Each vehicle's step, in order: the rule's vehicles decide together (`decide_together`),
    a plain autopilot flies toward its setpoint."""
    if all(isinstance(v, Vehicle) for v in vehicles):
        return [[state] for state in decide_together(vehicles, now)]
    return [v.step(now) for v in vehicles]


def _owes(vehicle: CommonVehicle) -> bool:
    """A FORMATION_TICK asked it for a decision not made yet (a plain autopilot is never asked)."""
    return isinstance(vehicle, Vehicle) and vehicle.decision_owed


def serve_fleet(
    vehicles: Sequence[CommonVehicle],
    links: Sequence[Link],
    running: Callable[[], bool] = lambda: True,
    clock: Callable[[], float] = time.monotonic,
) -> None:
    """Fly every vehicle on its link while running() holds, in one loop: announce them, keep
    their clocks, answer every frame, decide their slots together."""
    fleet = Fleet(vehicles, links, clock())
    with selectors.DefaultSelector() as selector:
        for member in fleet.members:
            selector.register(member.link.fileno(), selectors.EVENT_READ, member)
        fleet.start(clock())
        while running():
            fleet.keep_clocks(clock())
            fleet.receive([key.data for key, _ in selector.select(fleet.wait(clock()))], clock)
            # After the frames: those that queued up while this process was stalled still count.
            fleet.watch(clock())


def run_fleet(
    configs: Sequence[CommonConfig],
    connects: Sequence[str],
    signing_key: bytes | None = None,
    out: TextIO = sys.stdout,
    impairment: Impairment | None = None,
) -> int:
    """Run the vehicles, each on a link to its GCS address in connects, until SIGTERM or SIGINT,
    then print one JSON line per vehicle (as `formation vehicle` prints its own); LinkError if a
    link cannot be opened."""
    links: list[Link] = []
    try:
        for config, connect in zip(configs, connects, strict=True):
            links.append(open_link(config, connect, signing_key, impairment))
        vehicles = [vehicle_of(config, time.monotonic()) for config in configs]
        try:
            with until_stopped():
                serve_fleet(vehicles, links)
        finally:
            for vehicle, link in zip(vehicles, links, strict=True):
                print(report_line(vehicle, link), file=out, flush=True)
    finally:
        for link in links:
            link.close()
    return 0
