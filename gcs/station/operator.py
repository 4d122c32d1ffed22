"""The operator's commands inside the station (`Operator`): requests come from any thread (the
control endpoint's, the live view's), are carried out on the station's own, every turn of its
loop, and each is answered once every vehicle it names has answered: by COMMAND_ACK where MAVLink
has one, else at once (docs/processes.md#the-operators-commands)."""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from gcs.control.requests import (
    ACCEPTED,
    ALL,
    VEHICLE_COMMANDS,
    Action,
    Answer,
    Request,
    Result,
    error_reply,
    parse_request,
    reply,
)
from gcs.planning import formations
from gcs.planning.scenario import Scenario, Step
from gcs.station.events import CommandAnswered, CommandReceived, Event
from gcs.station.pilots import Pilots
from gcs.station.pilots.pilot import ANSWER_TIMEOUT_S
from gcs.station.planner import Planner
from gcs.station.roster import Roster
from gcs.station.swarm import Swarm, Tracked
from protocol.errors import InputError
from protocol.mavlink import MAVLinkMessage, VehicleId, dialect, vehicle_name
from protocol.messages import result_name

CALL_TIMEOUT_S = ANSWER_TIMEOUT_S + 5.0
"""A caller waits this long for the station's reply (a station stalled answers none)."""
MAX_WAITING = 64
"""More requests waiting to be taken are refused at once: a flood must not grow the queue."""
LANDED = "landed by the operator"
LEFT_BY = {Action.LAND: LANDED, Action.KILL: "motors stopped by the operator"}
"""Vehicles told to land or stopped leave the formation; the rest fly on (`LossPolicy`). Those
landed may take off again."""


@dataclass
class _Call:
    """A request as it came, from whom, and its reply once made."""

    data: object
    sender: str
    done: threading.Event = field(default_factory=threading.Event)
    reply: dict | None = None

    def answer(self, reply: dict) -> None:
        self.reply = reply
        self.done.set()


@dataclass
class _Pending:
    """A request being answered: the answers so far, the MAV_CMD each other vehicle's
    COMMAND_ACK will answer, and when it was taken."""

    call: _Call
    request: Request
    answers: dict[VehicleId, Answer]
    awaited: dict[VehicleId, int]
    taken_s: float
    extra: dict = field(default_factory=dict)
    """What its reply says besides the answers (status's vehicles, the scenario's state)."""


class Operator:
    """The station's command surface: its swarm, roster, pilots and planner (with its agenda),
    the groups named so far, and the station's event and clock."""

    def __init__(
        self,
        swarm: Swarm,
        roster: Roster,
        pilots: Pilots,
        planner: Planner,
        groups: dict[str, tuple[int, ...]],
        event: Callable[[Event], None],
        clock: Callable[[], float],
    ) -> None:
        self.swarm, self.roster, self.pilots = swarm, roster, pilots
        self.planner, self.agenda = planner, planner.agenda
        self.groups = dict(groups)
        self._event, self._clock = event, clock
        self._calls: queue.SimpleQueue[_Call] = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._waiting = 0
        self._closed = False
        self._pending: list[_Pending] = []

    # -- any thread ---------------------------------------------------------------------------

    def call(self, data: object, sender: str) -> dict:
        """A request (a JSON object) from `sender`, answered once the station has: every vehicle
        it names accepted, refused or timed out; an error reply for what cannot be taken."""
        call = _Call(data, sender)
        with self._lock:
            if self._closed:
                return error_reply("the station's run is over", data)
            if self._waiting >= MAX_WAITING:
                return error_reply(f"busy: {self._waiting} requests waiting", data)
            self._waiting += 1
            self._calls.put(call)
        if not call.done.wait(CALL_TIMEOUT_S):
            return error_reply(f"the station did not answer within {CALL_TIMEOUT_S:g} s", data)
        return call.reply

    def give(self, data: dict, sender: str, now: float) -> None:
        """On the station's thread: a command carried out at once (the scenario's), its answer
        an event as every command's."""
        self._take(_Call(data, sender), now)

    def close(self) -> None:
        """The run is over: what waits is answered so, and nothing more is taken."""
        with self._lock:
            self._closed = True
        while not self._calls.empty():
            call = self._calls.get()
            call.answer(error_reply("the station's run is over", call.data))
        for pending in self._pending:
            pending.call.answer(error_reply("the station's run is over", pending.call.data))
        self._pending = []

    # -- the station's thread -----------------------------------------------------------------

    def answered(self) -> bool:
        """Whether every command taken has been answered (within ANSWER_TIMEOUT_S it is)."""
        return not self._pending

    def service(self, now: float) -> None:
        """Every turn: the requests that came, and the answers that are complete or late."""
        while not self._calls.empty():
            call = self._calls.get()
            with self._lock:
                self._waiting -= 1
            self._take(call, now)
        for pending in list(self._pending):
            if now - pending.taken_s >= ANSWER_TIMEOUT_S:
                for key in pending.awaited:
                    pending.answers[key] = Answer(Result.TIMED_OUT)
                pending.awaited = {}
            if not pending.awaited:
                self._finish(pending)

    def acknowledged(self, vehicle: Tracked, ack: MAVLinkMessage) -> None:
        """A vehicle's COMMAND_ACK: the answer to the operator's command awaited from it."""
        if ack.result == dialect.MAV_RESULT_IN_PROGRESS:
            return
        for pending in self._pending:
            if pending.awaited.get(vehicle.id) != ack.command:
                continue
            del pending.awaited[vehicle.id]
            if ack.result == dialect.MAV_RESULT_ACCEPTED:
                pending.answers[vehicle.id] = ACCEPTED
            else:
                said = f": {vehicle.warning}" if vehicle.warning else ""
                pending.answers[vehicle.id] = Answer(Result.REFUSED, result_name(ack.result) + said)

    def _take(self, call: _Call, now: float) -> None:
        self._event(CommandReceived(call.sender, call.data))
        try:
            request = parse_request(call.data)
            targets = self._targets(request)
        except InputError as exc:
            call.answer(error_reply(str(exc), call.data))
            self._event(CommandAnswered(call.sender, _name(call.data), False, {}, str(exc)))
            return
        pending = _Pending(call, request, {}, {}, now)
        pending.extra = self._carry_out(pending, targets, now)
        self._pending.append(pending)
        if not pending.awaited:
            self._finish(pending)

    def _finish(self, pending: _Pending) -> None:
        self._pending.remove(pending)
        answers = {vehicle_name(key): a for key, a in sorted(pending.answers.items())}
        answered = reply(pending.request, answers, **pending.extra)
        pending.call.answer(answered)
        command, ok = str(pending.request.command), answered["ok"]
        self._event(CommandAnswered(pending.call.sender, command, ok, answered["results"]))

    def _targets(self, request: Request) -> list[VehicleId]:
        """The vehicles a request names: ALL (those flying, or before the first plan those
        present), a group's, or the ids given."""
        vehicles = request.vehicles
        if vehicles == ALL and request.command == Action.TAKEOFF:
            landed = [key for key, why in self.roster.left_out.items() if why == LANDED]
            return sorted({*self._flying(), *landed})
        if vehicles == ALL:
            return self._flying() or self.swarm.present()
        if isinstance(vehicles, str):
            if vehicles not in self.groups:
                known = ", ".join(sorted(self.groups)) or "none yet"
                raise InputError(f"{request.command}: no group {vehicles!r} (groups: {known})")
            vehicles = self.groups[vehicles]
        return [VehicleId(key) for key in vehicles]

    # -- the commands -------------------------------------------------------------------------

    def _carry_out(self, pending: _Pending, targets: list[VehicleId], now: float) -> dict:
        """Do what the request asks; returns what its reply says besides the answers."""
        request, answers = pending.request, pending.answers
        action = request.command
        if action == Action.STATUS:
            unknown = Answer(Result.REFUSED, "no such vehicle")
            answers |= {k: ACCEPTED if k in self.swarm.vehicles else unknown for k in targets}
            return {"vehicles": [self._status(key, now) for key in targets]}
        if action in VEHICLE_COMMANDS:
            for key in targets:
                self._act(pending, key, now)
            if action == Action.RESUME:
                self.agenda.paused = False
                return {"scenario": self.agenda.state}
            if len(self._flying()) < self.roster.minimum and self.roster.members:
                self.agenda.abort()  # too few left to fly: the run ends, it does not fail
                return {"scenario": self.agenda.state}
            return {}
        if action == Action.GROUP:
            self.groups[request.name] = tuple(targets)
            return {"group": {request.name: list(targets)}}
        if action in (Action.CONVERT, Action.RETURN):
            answers |= self._move_swarm(request, targets)
            return {}
        return {"scenario": self._scenario(action)}

    def _act(self, pending: _Pending, key: VehicleId, now: float) -> None:
        """One vehicle's hold, resume, land, kill or takeoff, through its pilot."""
        action = pending.request.command
        taking_off = action == Action.TAKEOFF
        problem = self._cannot_act(key, taking_off)
        if problem is not None:
            pending.answers[key] = Answer(Result.REFUSED, problem)
            return
        if taking_off and key not in self.roster.left_out:
            pending.answers[key] = ACCEPTED  # flying already
            return
        if taking_off:
            self.roster.take_back(key)
            altitude = pending.request.altitude or self.roster.config.layers.of(key)
            awaited = self.pilots.take_off(key, altitude, now)
        else:
            awaited = self.pilots.act(key, action, now)
        if action in LEFT_BY:
            self.roster.leave(key, LEFT_BY[action], now)
        if awaited is None:
            pending.answers[key] = ACCEPTED
        else:
            pending.awaited[key] = awaited

    def _cannot_act(self, key: VehicleId, taking_off: bool = False) -> str | None:
        """Why a vehicle cannot be commanded (None: it can); only one the operator landed takes
        off again."""
        vehicle = self.swarm.vehicles.get(key)
        if vehicle is None:
            return "no such vehicle"
        if vehicle.lost:
            return "lost"
        left = self.roster.left_out.get(key)
        if left is not None and not (taking_off and left == LANDED):
            return f"left out: {left}"
        if not vehicle.armed and not taking_off:
            return "not armed"
        return None

    def _move_swarm(self, request: Request, targets: list[VehicleId]) -> dict[VehicleId, Answer]:
        """convert and return move the whole swarm as one new phase, planned for every vehicle
        flying when it starts (the phase flown ends at its next slot)."""
        flying = self._flying()
        problem = None
        if request.vehicles != ALL:
            problem = f"{request.command} moves the whole swarm: name all vehicles"
        elif not self.roster.members:
            problem = "nothing flies yet: the swarm is still being gathered"
        elif request.command == Action.CONVERT:
            problem = self._convert(request, flying)
        else:
            self.agenda.return_home()
        answer = ACCEPTED if problem is None else Answer(Result.REFUSED, problem)
        return {key: answer for key in targets}

    def _flying(self) -> list[VehicleId]:
        """The members flying on: not lost, not left."""
        return [s for s in self.roster.flying() if s not in self.roster.left_out]

    def _convert(self, request: Request, flying: list[VehicleId]) -> str | None:
        """Queue the conversion if it can be planned for the vehicles flying; else why not."""
        area = request.area or self.agenda.area
        try:
            formations.make(request.shape, len(flying), area)
        except InputError as exc:
            return str(exc)
        leader = None
        if request.leader is not None:
            if request.leader not in flying:
                return f"leader {request.leader} is not a vehicle flying"
            leader = self.roster.robot[VehicleId(request.leader)]
        step = Step(request.shape, request.mode, request.center, leader, area=area)
        problem = self._outside_fence(step)
        if problem is None:
            self.agenda.convert(step)
        return problem

    def _outside_fence(self, step: Step) -> str | None:
        """How a conversion of the members from where they are leaves the station's fence."""
        conversion = Scenario("convert", len(self.roster.members), step.area, (step,))
        problem = self.planner.outside_fence(conversion)
        return None if problem is None else f"the plan leaves the fence: {problem}"

    def _scenario(self, action: Action) -> str:
        """start, pause, next and abort, on the agenda; returns what the scenario does now."""
        agenda = self.agenda
        if action == Action.START:
            agenda.started = True
        elif action == Action.PAUSE:
            agenda.paused = True
        elif action == Action.NEXT:
            agenda.skip()
        else:
            agenda.abort()
        return agenda.state

    def _status(self, key: VehicleId, now: float) -> dict:
        """One vehicle as the station knows it."""
        vehicle = self.swarm.vehicles.get(key)
        if vehicle is None:
            return {"vehicle": vehicle_name(key), "known": False}
        state = vehicle.state
        position = vehicle.reported or (vehicle.position if state or vehicle.before_loss else None)
        return {
            "vehicle": vehicle_name(key),
            "kind": None if vehicle.kind is None else str(vehicle.kind),
            "mode": vehicle.custom_mode,
            "armed": vehicle.armed,
            "position": None if position is None else [float(v) for v in position],
            "altitude": vehicle.altitude,
            "flight": _flight(vehicle.landed_state),
            "battery": vehicle.battery,
            "phase": None if state is None else state.phase,
            "flags": None if state is None else int(state.flags),
            "last_heard_s": round(now - vehicle.heard_s, 3),
            "frames_lost": vehicle.missing_frames,
            "member": key in self.roster.robot,
            "lost": vehicle.lost,
            "left_out": self.roster.left_out.get(key),
        }


def _flight(landed_state: int | None) -> str | None:
    """MAV_LANDED_STATE in words: "on ground", "in air", "takeoff", "landing" (None: not told)."""
    entry = dialect.enums["MAV_LANDED_STATE"].get(landed_state) if landed_state else None
    if entry is None:
        return None
    return entry.name.removeprefix("MAV_LANDED_STATE_").replace("_", " ").lower()


def _name(data: object) -> str:
    command = data.get("command") if isinstance(data, dict) else None
    return command if isinstance(command, str) else "?"
