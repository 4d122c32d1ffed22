"""The operator's commands as data: a request (a JSON object, from `formation ctl`, a Foxglove
service call or the Python client) checked into a `Request`, and the typed answer each vehicle
gives (docs/processes.md#the-operators-commands). No sockets and no station here."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from gcs.planning.altitude import flight_altitude
from gcs.planning.modes import Mode
from protocol.errors import InputError

ALL = "all"
"""The vehicles a command is for when it names none: the whole swarm."""


class Action(StrEnum):
    """What the operator can ask of a running station (the request's "command")."""

    STATUS = "status"
    HOLD = "hold"
    RESUME = "resume"
    LAND = "land"
    KILL = "kill"
    TAKEOFF = "takeoff"
    CONVERT = "convert"
    RETURN = "return"
    START = "start"
    PAUSE = "pause"
    NEXT = "next"
    ABORT = "abort"
    GROUP = "group"


COMMANDS: tuple[str, ...] = tuple(Action)
VEHICLE_COMMANDS = (Action.HOLD, Action.RESUME, Action.LAND, Action.KILL, Action.TAKEOFF)
"""The commands each vehicle answers for itself (by COMMAND_ACK where MAVLink has one)."""
_OPTIONS: dict[Action, frozenset[str]] = {
    Action.STATUS: frozenset({"vehicles"}),
    **{command: frozenset({"vehicles"}) for command in VEHICLE_COMMANDS},
    Action.KILL: frozenset({"vehicles", "confirm"}),
    Action.TAKEOFF: frozenset({"vehicles", "altitude"}),
    Action.CONVERT: frozenset({"vehicles", "shape", "mode", "center", "leader", "area"}),
    Action.RETURN: frozenset({"vehicles"}),
    Action.GROUP: frozenset({"name", "vehicles"}),
}
_COMMON = frozenset({"command", "id"})
Targets = str | tuple[int, ...]
"""ALL, a group's name, or vehicle ids (swarm-wide)."""


class Result(StrEnum):
    """What one vehicle answered a command."""

    ACCEPTED = "accepted"
    REFUSED = "refused"
    TIMED_OUT = "timed out"


@dataclass(frozen=True)
class Answer:
    result: Result
    reason: str | None = None

    def as_dict(self) -> dict:
        return {"result": str(self.result)} | ({"reason": self.reason} if self.reason else {})


ACCEPTED = Answer(Result.ACCEPTED)


@dataclass(frozen=True)
class Request:
    """A checked request: `vehicles` the targets (kill: only with `confirm`, and for ALL only
    with confirm ALL as well); convert's shape, mode, center, leader (a vehicle id) and area;
    takeoff's altitude (None: the station's); group's name; `id` the sender's, given back in
    the reply."""

    command: Action
    vehicles: Targets = ALL
    shape: str | None = None
    mode: Mode = Mode.CENTER
    center: tuple[float, float] | None = None
    leader: int | None = None
    area: float | None = None
    altitude: float | None = None
    name: str | None = None
    id: object = None


def parse_request(data: object) -> Request:
    """A request checked whole: InputError naming what is wrong."""
    if not isinstance(data, dict):
        raise InputError("a request is a JSON object")
    command = data.get("command")
    if command not in COMMANDS:
        raise InputError(f"unknown command {command!r}: expected one of {', '.join(COMMANDS)}")
    command = Action(command)
    unknown = set(data) - _COMMON - _OPTIONS.get(command, frozenset())
    if unknown:
        raise InputError(f"{command}: unknown options {sorted(unknown)}")
    vehicles = _targets(data.get("vehicles", ALL), command)
    if command == Action.KILL:
        _check_confirmed(data.get("confirm"), vehicles)
    if command == Action.GROUP:
        return _group(data, vehicles)
    if command == Action.CONVERT:
        return _convert(data, vehicles)
    altitude = data.get("altitude")
    if altitude is not None:
        altitude = flight_altitude(altitude, f"{command}: altitude")
    return Request(command, vehicles, altitude=altitude, id=data.get("id"))


def _targets(value: object, command: Action) -> Targets:
    if isinstance(value, str):
        if not value:
            raise InputError(f"{command}: vehicles must be 'all', a group's name or a list of ids")
        return value
    if isinstance(value, list) and value and all(_is_id(v) for v in value):
        return tuple(sorted(set(value)))
    raise InputError(f"{command}: vehicles must be 'all', a group's name or a list of ids")


def _is_id(value: object) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and value > 0


def _check_confirmed(confirm: object, vehicles: Targets) -> None:
    """An emergency motor stop is never sent by mistake: named twice for the whole swarm."""
    if vehicles == ALL:
        if confirm != ALL:
            raise InputError("kill all: confirm with 'all' as well (ctl: kill all --confirm all)")
    elif confirm is not True and confirm != ALL:
        raise InputError("kill: refused without confirm (ctl: kill IDS --confirm)")


def _group(data: dict, vehicles: Targets) -> Request:
    name = data.get("name")
    if not isinstance(name, str) or not name.isidentifier():
        raise InputError(f"group: a name must be a word (letters, digits, _), got {name!r}")
    if name == ALL or isinstance(vehicles, str):
        raise InputError(f"group {name}: give the group a list of vehicle ids, not a name")
    return Request(Action.GROUP, vehicles, name=name, id=data.get("id"))


def _convert(data: dict, vehicles: Targets) -> Request:
    shape = data.get("shape")
    if not isinstance(shape, str) or not shape:
        raise InputError("convert: a shape is needed (one of the shapes or a slots file)")
    mode = data.get("mode", Mode.CENTER)
    if mode not in (Mode.LEADER, Mode.CENTER):
        raise InputError(f"convert: mode must be leader or center, got {mode!r}")
    center = data.get("center")
    if center is not None:
        if not (isinstance(center, list) and len(center) == 2 and all(map(_finite, center))):
            raise InputError("convert: center must be [x, y], two finite numbers")
        center = (float(center[0]), float(center[1]))
    leader = data.get("leader")
    if leader is not None and not _is_id(leader):
        raise InputError(f"convert: leader must be a vehicle id, got {leader!r}")
    area = data.get("area")
    if area is not None and not (_finite(area) and area > 0):
        raise InputError(f"convert: area must be a positive number of m², got {area!r}")
    mode = Mode(mode)
    if mode == Mode.CENTER and leader is not None:
        raise InputError("convert: a leader is given only in leader mode")
    if mode == Mode.LEADER and center is not None:
        raise InputError("convert: a center is given only in center mode")
    return Request(Action.CONVERT, vehicles, shape, mode, center, leader, area, id=data.get("id"))


def _finite(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def reply(request: Request | None, answers: dict[str, Answer], **extra: object) -> dict:
    """The reply to a request: ok when every vehicle accepted, each one's answer by name."""
    head = {} if request is None else {"command": str(request.command), "id": request.id}
    results = {name: answer.as_dict() for name, answer in answers.items()}
    ok = all(a.result == Result.ACCEPTED for a in answers.values())
    return head | {"ok": ok, "results": results} | extra


def error_reply(message: str, data: object = None) -> dict:
    """The reply to a request that could not be taken (bad input, or no station to answer)."""
    request_id = data.get("id") if isinstance(data, dict) else None
    return {"ok": False, "error": message, "id": request_id}
