"""What the ground station tells an observer (a recorder, a display): every frame, its events,
and the scene once per slot. The default observer does nothing."""

from __future__ import annotations

from enum import StrEnum
from typing import Protocol

from protocol.address import SockAddr
from protocol.link import Direction
from protocol.mavlink import MAVLinkMessage, VehicleId

Point = tuple[float, float]


class EventKind(StrEnum):
    """What the station tells an observer happened (the recording's /events)."""

    VEHICLE_FOUND = "vehicle_found"
    VEHICLE_LOST = "vehicle_lost"
    VEHICLE_ADMITTED = "vehicle_admitted"
    VEHICLE_EXITED = "vehicle_exited"
    """The launcher saw a vehicle's process end."""
    VEHICLE_KIND = "vehicle_kind"
    """A vehicle found to be a stock autopilot, whose rule the station hosts."""
    VEHICLE_REFUSED = "vehicle_refused"
    """A stock autopilot refused arming or its setpoint mode, or never answered: left out."""
    VEHICLE_WAITING = "vehicle_waiting"
    """A stock autopilot on its way to flight waits for something new (arming refused while it
    boots, its climb), or on its way down."""
    LANDED = "landed"
    """The run is over: the vehicles told to land are down (or given up)."""
    VEHICLE_HOME = "vehicle_home"
    """A vehicle sent home on a low battery is there, and lands."""
    VEHICLE_STATUS = "vehicle_status"
    """A vehicle's STATUSTEXT (its failsafe entered and left, refusals)."""
    REPLANNED = "replanned"
    """The swarm changed: the phases not flown yet are planned again (the plan follows)."""
    PLAN_COMPUTED = "plan_computed"
    PHASE_STARTED = "phase_started"
    PHASE_FINISHED = "phase_finished"
    SLOT_RATE = "slot_rate"
    """The station lowered its real-time slot rate, behind real time, or raised it again."""
    REFUSED_INPUT = "refused_input"
    COMMAND_RECEIVED = "command_received"
    """An operator's request, as it came, and who sent it."""
    COMMAND_ANSWERED = "command_answered"
    """What the station answered it: each vehicle's answer, or why it was not taken."""
    LINK_SUMMARY = "link_summary"
    """The link's counters (frames, refusals, impairment) when the run ends."""


class Observer(Protocol):
    """The station calls these; times are Unix seconds (the link's clock)."""

    def frame(
        self,
        direction: Direction,
        time_s: float,
        peer: SockAddr,
        raw: bytes,
        msg: MAVLinkMessage | None,
        network: int = 0,
    ) -> None:
        """Every frame received (msg None if the link dropped it) or sent on the station's link
        for `network` (`protocol.networks.Networks.set_frame_hook`)."""

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        """An event with JSON-ready data (`gcs.station.events`: `Event.as_dict`)."""

    def scene(
        self,
        time_s: float,
        positions: dict[VehicleId, Point],
        goals: dict[VehicleId, Point],
        slots: list[Point],
        references: dict[VehicleId, VehicleId],
        altitudes: dict[VehicleId, float],
    ) -> None:
        """Once per slot: positions as reported and goals by vehicle id, the formation's slots in
        the local frame, each follower's reference vehicle id (leader mode), and each vehicle's
        altitude above its home as it reports it (0 on the plane)."""

    def close(self) -> None:
        """The station is done."""


class NullObserver:
    """Observes nothing."""

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        pass

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        pass

    def scene(self, time_s, positions, goals, slots, references, altitudes) -> None:
        pass

    def close(self) -> None:
        pass


class Observers:
    """Several observers as one: each call goes to every one, in order."""

    def __init__(self, *observers: Observer) -> None:
        self._observers = observers

    def frame(self, direction, time_s, peer, raw, msg, network=0) -> None:
        for observer in self._observers:
            observer.frame(direction, time_s, peer, raw, msg, network)

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        for observer in self._observers:
            observer.event(time_s, kind, data)

    def scene(self, time_s, positions, goals, slots, references, altitudes) -> None:
        for observer in self._observers:
            observer.scene(time_s, positions, goals, slots, references, altitudes)

    def close(self) -> None:
        for observer in self._observers:
            observer.close()
