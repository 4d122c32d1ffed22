"""The interface every vehicle kind's pilot implements (`Pilot`), and what pilots are given."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

from gcs.control.requests import Action
from gcs.evaluation.report import SimParams
from gcs.planning.altitude import Layers
from gcs.station.pilots.handshake import READY_TIMEOUT_S
from gcs.station.swarm import Tracked, VehicleKind
from protocol.geodetic import DEFAULT_ORIGIN, Origin
from protocol.mavlink import MAVLinkMessage, VehicleId
from protocol.networks import Networks
from vehicle_sim.fence import Fence

ANSWER_TIMEOUT_S = 5.0
"""A vehicle's COMMAND_ACK to an operator's command is awaited (and the command repeated) this
long."""
Taken = tuple[VehicleId, MAVLinkMessage]
"""A FORMATION_STATE a pilot made for one of its vehicles (a hosted model's decision), for the
station to take as if that vehicle had sent it."""


@dataclass(frozen=True)
class Briefing:
    """What every pilot of a station is given: the run's rule and seed, its clock (lockstep or
    real time at slot_rate), the station's links, and how its vehicles fly: at their layers'
    altitudes above their homes, a stock autopilot ready within ready_s of being found (the
    station's fence, if any, uploaded to it), positions around origin."""

    sim: SimParams
    seed: int
    lockstep: bool
    slot_rate: float
    networks: Networks
    layers: Layers = Layers()
    ready_s: float = READY_TIMEOUT_S
    origin: Origin = DEFAULT_ORIGIN
    fence: Fence | None = None


class Pilot(ABC):
    """Everything the station does for the vehicles of one kind: one pilot per kind and station.
    `recognises` and `adopt` make a vehicle its own; the station then asks it to bring the vehicle
    to flight (`ask`, `service`) until it is `ready`, gives it its `order` for the phase, relays it
    the states it senses (`relay`) and runs its `slot`s."""

    kind: ClassVar[VehicleKind]

    def __init__(self, briefing: Briefing) -> None:
        self.briefing = briefing
        self.networks = briefing.networks

    @classmethod
    def recognises(cls, vehicle: Tracked, now: float) -> bool:
        """Whether a vehicle of no kind yet, whose HEARTBEAT names this kind's autopilot, is of
        this kind by now."""
        return False

    def adopt(self, vehicle: Tracked, now: float) -> list[Taken]:
        """Fly this vehicle from now on; returns what it says first."""
        return []

    @abstractmethod
    def drop(self, key: VehicleId) -> None:
        """The vehicle was lost: if it comes back, it is told apart anew."""

    def failures(self) -> dict[VehicleId, str]:
        """Its vehicles that will not fly (refused to, or never answered), and why."""
        return {}

    def waiting(self, now: float) -> dict[VehicleId, tuple[str, float]]:
        """Its vehicles on their way to flight: what each waits for, and for how long."""
        return {}

    def land(self, vehicles: Sequence[Tracked], now: float) -> None:
        """Land these vehicles (the run is over, or the operator said so)."""
        for vehicle in vehicles:
            self.act(vehicle, Action.LAND, now)

    @abstractmethod
    def act(self, vehicle: Tracked, action: Action, now: float) -> int | None:
        """The operator's hold, resume, land or kill for this vehicle: the MAV_CMD whose
        COMMAND_ACK answers it (the pilot sends it, and again until the answer comes), or None:
        the station did it itself."""

    @abstractmethod
    def take_off(self, vehicle: Tracked, altitude: float, now: float) -> int | None:
        """The operator's takeoff of a vehicle landed: to flight again, at altitude metres above
        its home; the MAV_CMD whose COMMAND_ACK answers it, as `act`."""

    def landed(self, vehicle: Tracked) -> bool:
        """Whether a vehicle told to land is down and disarmed (or will not be)."""
        return True

    @abstractmethod
    def heard(self, vehicle: Tracked, msg: MAVLinkMessage, now: float) -> None:
        """A frame from one of its vehicles, after the swarm's bookkeeping."""

    def service(self, now: float) -> list[Taken]:
        """Every turn of the station's loop: the work due for its vehicles."""
        return []

    def paced(self, slot_rate: float) -> None:  # noqa: B027 (most kinds keep no clock)
        """The station's real-time slot rate changed (its vehicles were told by FORMATION_CLOCK);
        the briefing's was the first."""

    @abstractmethod
    def ask(self, vehicle: Tracked, now: float) -> None:
        """Bring a vehicle that is not ready yet to flight (asked every round until it is)."""

    @abstractmethod
    def ready(self, vehicle: Tracked) -> bool:
        """Whether the vehicle can fly a phase."""

    @abstractmethod
    def acknowledged(self, vehicle: Tracked, order: MAVLinkMessage) -> bool:
        """Whether the vehicle pursues this order (`gcs.station.messages.acknowledged`)."""

    @abstractmethod
    def order(self, vehicle: Tracked, order: MAVLinkMessage, now: float) -> list[Taken]:
        """Send the vehicle its order for the phase (again every `StationConfig.order_period_s`)."""

    @abstractmethod
    def relay(
        self, state: MAVLinkMessage, sender: VehicleId, receivers: Sequence[VehicleId], now: float
    ) -> None:
        """A vehicle's state to those of its vehicles that sense it or follow it."""

    @abstractmethod
    def slot(
        self, vehicles: Sequence[Tracked], tick: MAVLinkMessage | None, now: float
    ) -> list[Taken]:
        """A slot of its flying vehicles: in lockstep it begins with this FORMATION_TICK, in
        real time (tick None) the slot has ended."""

    @abstractmethod
    def remind(self, vehicles: Sequence[Tracked], tick: MAVLinkMessage) -> None:
        """Lockstep: the tick again to those of its vehicles whose decision has not come."""
