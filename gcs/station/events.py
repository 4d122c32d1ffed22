"""The station's events, one dataclass per `EventKind`, and their one serialisation: `as_dict`,
the JSON-ready data every observer gets (the recording's /events, the `--events` lines, the live
view), by `Event.tell`."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from gcs.station.membership import LossPolicy
from gcs.station.observer import EventKind, Observer, Point
from protocol.mavlink import VehicleId

if TYPE_CHECKING:
    from gcs.station.flight import PhaseResult


@dataclass(frozen=True)
class Event:
    """An event: its fields are its data, in order."""

    event_kind: ClassVar[EventKind]

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def tell(self, observer: Observer, time_s: float) -> None:
        """The event to an observer, at time_s (Unix seconds)."""
        observer.event(time_s, self.event_kind, self.as_dict())


@dataclass(frozen=True)
class VehicleFound(Event):
    event_kind = EventKind.VEHICLE_FOUND
    vehicle: VehicleId
    address: list
    """Where its first frame came from (host, port)."""


@dataclass(frozen=True)
class VehicleLost(Event):
    event_kind = EventKind.VEHICLE_LOST
    vehicle: VehicleId
    silent_s: float


@dataclass(frozen=True)
class VehicleAdmitted(Event):
    event_kind = EventKind.VEHICLE_ADMITTED
    vehicle: VehicleId


@dataclass(frozen=True)
class VehicleExited(Event):
    event_kind = EventKind.VEHICLE_EXITED
    vehicle: VehicleId
    status: int
    """Its process's exit status."""


@dataclass(frozen=True)
class VehicleKindFound(Event):
    event_kind = EventKind.VEHICLE_KIND
    vehicle: VehicleId
    kind: str
    position: Point | None


@dataclass(frozen=True)
class VehicleRefused(Event):
    event_kind = EventKind.VEHICLE_REFUSED
    vehicle: VehicleId
    reason: str


@dataclass(frozen=True)
class VehicleWaiting(Event):
    """A stock autopilot on its way to flight (or to the ground) waits for something new."""

    event_kind = EventKind.VEHICLE_WAITING
    vehicle: VehicleId
    kind: str
    waiting_for: str
    waited_s: float


@dataclass(frozen=True)
class Landed(Event):
    """The run is over: the vehicles told to land that are down and disarmed, after_s after the
    order; those that were not within the timeout."""

    event_kind = EventKind.LANDED
    landed: list[VehicleId]
    not_landed: list[VehicleId]
    after_s: float


@dataclass(frozen=True)
class VehicleHome(Event):
    """flown_s: since it was sent home (`gcs.station.homing`); at: where it reports being."""

    event_kind = EventKind.VEHICLE_HOME
    vehicle: VehicleId
    flown_s: float
    at: Point


@dataclass(frozen=True)
class VehicleStatus(Event):
    event_kind = EventKind.VEHICLE_STATUS
    vehicle: VehicleId
    severity: int
    text: str


@dataclass(frozen=True)
class Replanned(Event):
    """lost: the members gone, silent or `left` (refused, landed or stopped by the operator);
    after_s: since the first loss or admission that changed the swarm."""

    event_kind = EventKind.REPLANNED
    lost: list[VehicleId]
    admitted: list[VehicleId]
    policy: LossPolicy
    vehicles: int
    hole: bool
    after_s: float
    left: list[VehicleId]


@dataclass(frozen=True)
class PlanComputed(Event):
    """leader: the vehicle that leads (leader mode); goals: each member's, by vehicle."""

    event_kind = EventKind.PLAN_COMPUTED
    phase: int
    name: str
    kind: str
    estimated_cost: float
    leader: VehicleId | None
    center: list[float] | None
    goals: dict[VehicleId, list[float]]


@dataclass(frozen=True)
class PhaseStarted(Event):
    event_kind = EventKind.PHASE_STARTED
    phase: int
    name: str
    slot: int
    vehicles: int


@dataclass(frozen=True)
class PhaseFinished(Event):
    """Its data: the phase's number, then the result's (`PhaseResult.as_dict`)."""

    event_kind = EventKind.PHASE_FINISHED
    phase: int
    result: PhaseResult

    def as_dict(self) -> dict:
        return {"phase": self.phase} | self.result.as_dict()


@dataclass(frozen=True)
class RefusedInput(Event):
    event_kind = EventKind.REFUSED_INPUT
    reason: str
    vehicle: VehicleId
    """Who sent it (it may be no vehicle the station knows)."""


@dataclass(frozen=True)
class CommandReceived(Event):
    event_kind = EventKind.COMMAND_RECEIVED
    sender: str
    request: object


@dataclass(frozen=True)
class CommandAnswered(Event):
    """results: each vehicle's answer by name; error: why the request was not taken."""

    event_kind = EventKind.COMMAND_ANSWERED
    sender: str
    command: str
    ok: bool
    results: dict
    error: str | None = None


@dataclass(frozen=True)
class SlotRateChanged(Event):
    """The station changed its real-time slot rate (`gcs.station.pace`): behind, the share of
    real time it had lost (0: it had room to go faster); text, the progress line."""

    event_kind = EventKind.SLOT_RATE
    rate: float
    behind: float
    text: str


@dataclass(frozen=True)
class LinkSummary(Event):
    """Its data: the counters themselves (`Station.summary`)."""

    event_kind = EventKind.LINK_SUMMARY
    counters: dict

    def as_dict(self) -> dict:
        return self.counters
