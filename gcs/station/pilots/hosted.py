"""The pilot of stock autopilots (PX4, ArduPilot: `px4`, `ardupilot`), which fly position
setpoints and know nothing of our dialect: the station hosts their follower rule (docs/
processes.md, "Vehicle kinds").

Recognised: a HEARTBEAT that names the kind's autopilot, no FORMATION_STATE for KIND_WAIT_S since
the vehicle was found, and a GLOBAL_POSITION_INT: a stock autopilot is placed by that, in the
station's plane (`Tracked.placed`: its LOCAL_POSITION_NED only where the two agree).

Each hosted vehicle has a model in the station: a `vehicle_sim.vehicle.Vehicle`, the very logic
an own-rule vehicle runs, fed what the station would send that vehicle (its orders, its
neighbours' relayed states, ticks). Every slot the models of a kind's flying vehicles decide
together (`decide_together`: one call of `slot_moves`, the noise keyed by each one's id and the
run's seed, as the batch simulator draws it). The station sends each autopilot its model's new
position as a SET_POSITION_TARGET_GLOBAL_INT at the flight altitude (its LOCAL_NED frame is around
its own EKF origin, not the station's), streamed every SETPOINT_PERIOD_S, and takes each
model's FORMATION_STATE (packed under the hosted vehicle's system id and network, signed with the
station's key if it signs) as if the vehicle had sent it, relaying it to its neighbours as any
other. The model's echo of a setpoint order is what confirms the order.

Positions: in real time a model starts each slot where its autopilot reports being; in lockstep
it keeps its exact float64 position, and its decision is released only once the autopilot
reports being within AT_SETPOINT_M of the setpoint, so the next tick waits for the flight.

Before flying, a `Handshake` takes the autopilot's setpoint mode, arms it, takes off (the kind's
`steps`) and waits for its climb to the flight altitude; setpoints (the vehicle's position at the
altitude) stream from adoption on, so PX4 finds a stream when asked for OFFBOARD and climbs to it
once armed. At the end of the run `land` lands it; `landed` once it has disarmed.
"""

from __future__ import annotations

import math
import time
from abc import abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from gcs.control.requests import Action
from gcs.station.messages import pursues
from gcs.station.pilots.fence_upload import FenceUpload, Param, fence_items
from gcs.station.pilots.handshake import Command, Handshake, SetpointMode
from gcs.station.pilots.pilot import Briefing, Pilot, Taken
from gcs.station.swarm import Tracked
from protocol.mavlink import VEHICLE_COMPID, MAVLinkMessage, VehicleId, dialect
from protocol.messages import global_position_target, stream_requests
from protocol.signing import keep_fresh, sign_outgoing
from vehicle_sim.fence import Fence
from vehicle_sim.slot_decisions import decide_together
from vehicle_sim.vehicle import Vehicle, VehicleConfig

KIND_WAIT_S = 2.5
"""A PX4 or ArduPilot heartbeat with no FORMATION_STATE for this long is a stock autopilot: the
station has asked it for a state twice by then, which our vehicles answer at once."""
SETPOINT_PERIOD_S = 0.2
"""Setpoints are re-sent this often (5 Hz): PX4 leaves OFFBOARD below 2 Hz, and refuses to enter
it unless the latest setpoint is under 0.5 s old."""
AT_SETPOINT_M = 0.05
"""Lockstep: a hosted vehicle is at its setpoint within this distance (GLOBAL_POSITION_INT's
1e-7 degrees are 1.1 cm; LOCAL_POSITION_NED's float32, under a millimetre in the arena)."""
MODEL_FENCE = Fence.rectangle((-1e7, -1e7), (1e7, 1e7))
"""A model refuses no setpoint its autopilot would take: the autopilot checks its own fence."""
KEPT = ("FORMATION_STATE", "POSITION_TARGET_LOCAL_NED")
"""The models' answers the station uses: their states, and their echoes of setpoint orders."""


@dataclass
class Model:
    """One hosted vehicle: the vehicle as the station knows it, its model, handshake, the setpoint
    its autopilot flies, the order setpoint its model confirmed, and (lockstep) a decision waiting
    for the autopilot to reach that setpoint."""

    vehicle: Tracked
    model: Vehicle
    handshake: Handshake
    encoder: dialect.MAVLink
    setpoint: np.ndarray
    sent_s: float = -math.inf
    confirmed: tuple[float, float] | None = None
    waiting: MAVLinkMessage | None = None
    fence: FenceUpload | None = None
    """The station's fence on its way to the autopilot (None: the station has none)."""

    def packed(self, msg: MAVLinkMessage) -> MAVLinkMessage:
        """msg as the vehicle would have sent it: packed under its system id."""
        keep_fresh(self.encoder, time.time())
        msg.pack(self.encoder)
        self.encoder.seq = (self.encoder.seq + 1) % 256
        return msg


class Hosted(Pilot):
    """A stock autopilot whose rule the station hosts; a kind names the mode it flies setpoints
    in, and the steps that bring it to flight."""

    mode: ClassVar[SetpointMode]
    stream_on_ground: ClassVar[bool]
    """Whether setpoints stream before it has climbed to the flight altitude."""

    @classmethod
    @abstractmethod
    def steps(cls, altitude: float) -> list[Command]:
        """The commands that bring a vehicle of this kind to flight at altitude, in order."""

    @classmethod
    @abstractmethod
    def fence_params(cls, fence: Fence) -> list[Param]:
        """The parameters (name, value) that enable an uploaded fence, its ceiling and its
        breach action on this kind, in order."""

    def __init__(self, briefing: Briefing) -> None:
        super().__init__(briefing)
        self.vehicles: dict[VehicleId, Model] = {}
        self._signing_key = briefing.networks.links[0].signing_key
        self._slot_rate = briefing.slot_rate

    @classmethod
    def recognises(cls, vehicle: Tracked, now: float) -> bool:
        return vehicle.geodetic is not None and now - vehicle.found_s >= KIND_WAIT_S

    def adopt(self, vehicle: Tracked, now: float) -> list[Taken]:
        """A new model from where the autopilot reports being (a new one if it was hosted before
        and came back); returns its first state."""
        briefing = self.briefing
        config = VehicleConfig(
            vehicle.sysid,
            vehicle.placed,
            fence=MODEL_FENCE,
            network=vehicle.network,
            seed=briefing.seed,
            rule=briefing.sim.rule,
            lockstep=briefing.lockstep,
            slot_rate=self._slot_rate,
        )
        model = Vehicle(config, now)
        encoder = dialect.MAVLink(None, srcSystem=vehicle.sysid, srcComponent=VEHICLE_COMPID)
        if self._signing_key is not None:
            sign_outgoing(encoder, self._signing_key, vehicle.network, time.time())
        handshake = self._handshake(briefing.layers.of(vehicle.id), now)
        hosted = Model(vehicle, model, handshake, encoder, model.position.copy())
        if briefing.fence is not None:
            items = fence_items(briefing.fence, briefing.origin, vehicle.sysid)
            hosted.fence = FenceUpload(vehicle.sysid, items, self.fence_params(briefing.fence))
        self.vehicles[vehicle.id] = hosted
        for request in stream_requests(vehicle.sysid):  # again: a PX4 had no need to be asked
            self.networks.send(request, vehicle.id)
        return [(vehicle.id, hosted.packed(model.last_state))]

    def _handshake(self, altitude: float, now: float) -> Handshake:
        """The steps to flight at altitude, from now."""
        ready_s = self.briefing.ready_s
        return Handshake(self.mode, self.steps(altitude), altitude, ready_s, now)

    def drop(self, key: VehicleId) -> None:
        self.vehicles.pop(key, None)

    def paced(self, slot_rate: float) -> None:
        """The models decide at the station's pace, as its own vehicles do."""
        self._slot_rate = slot_rate
        for hosted in self.vehicles.values():
            hosted.model.slot_rate = slot_rate

    def failures(self) -> dict[VehicleId, str]:
        """Its vehicles whose handshake failed, or that refused the fence."""
        failed = {s: h.handshake.failure for s, h in self.vehicles.items() if h.handshake.failure}
        refused = {
            s: h.fence.failure for s, h in self.vehicles.items() if h.fence and h.fence.failure
        }
        return refused | failed

    def waiting(self, now: float) -> dict[VehicleId, tuple[str, float]]:
        return {
            key: (h.handshake.waiting, h.handshake.waited(now))
            for key, h in self.vehicles.items()
            if h.handshake.failure is None and h.handshake.stuck(now)
        }

    def heard(self, vehicle: Tracked, msg: MAVLinkMessage, now: float) -> None:
        """A COMMAND_ACK to its handshake; its side of the fence's upload."""
        hosted = self.vehicles[vehicle.id]
        if msg.get_type() == "COMMAND_ACK":
            hosted.handshake.acknowledged(msg, now, vehicle.warning)
        elif hosted.fence is not None:
            reply = hosted.fence.heard(msg, now)
            if reply is not None:
                self.networks.send(reply, vehicle.id)

    def act(self, vehicle: Tracked, action: Action, now: float) -> int | None:
        """Hold and resume are its model's (its setpoint stays where it is, or goes on); land
        is NAV_LAND, kill a forced disarm, each by its handshake, its setpoint stream stopped."""
        hosted = self.vehicles[vehicle.id]
        if action in (Action.HOLD, Action.RESUME):
            hosted.model.paused = action == Action.HOLD
            return None
        if action == Action.LAND:
            hosted.handshake.land(now)
            return dialect.MAV_CMD_NAV_LAND
        hosted.handshake.kill(now)
        return dialect.MAV_CMD_COMPONENT_ARM_DISARM

    def take_off(self, vehicle: Tracked, altitude: float, now: float) -> int:
        """Its steps to flight again, to altitude; answered by its arming's COMMAND_ACK."""
        hosted = self.vehicles[vehicle.id]
        hosted.handshake = self._handshake(altitude, now)
        if vehicle.placed is not None:
            hosted.setpoint = np.array(vehicle.placed, dtype=float)
        return dialect.MAV_CMD_COMPONENT_ARM_DISARM

    def landed(self, vehicle: Tracked) -> bool:
        """Disarmed since NAV_LAND was accepted, or given up."""
        handshake = self.vehicles[vehicle.id].handshake
        return handshake.failure is not None or (not vehicle.armed and handshake.done)

    def ask(self, vehicle: Tracked, now: float) -> None:
        """Nothing: its handshake arms it and sets its mode (`service`)."""

    def ready(self, vehicle: Tracked) -> bool:
        """In the air at its altitude, with the station's fence (if any) its own."""
        hosted = self.vehicles[vehicle.id]
        fenced = hosted.fence is None or hosted.fence.done
        return vehicle.armed and vehicle.state is not None and hosted.handshake.done and fenced

    def acknowledged(self, vehicle: Tracked, order: MAVLinkMessage) -> bool:
        return pursues(vehicle.state, self.vehicles[vehicle.id].confirmed, order)

    def order(self, vehicle: Tracked, order: MAVLinkMessage, now: float) -> list[Taken]:
        """The order to the model; its state comes back, its echo confirms a setpoint."""
        taken = []
        for reply in self._deliver(self.vehicles[vehicle.id], order, now):
            if reply.get_type() == "FORMATION_STATE":
                taken.append((vehicle.id, reply))
            else:
                self.vehicles[vehicle.id].confirmed = (reply.x, reply.y)
        return taken

    def relay(
        self, state: MAVLinkMessage, sender: VehicleId, receivers: Sequence[VehicleId], now: float
    ) -> None:
        for key in receivers:
            self._deliver(self.vehicles[key], state, now)

    def _deliver(self, hosted: Model, msg: MAVLinkMessage, now: float) -> list[MAVLinkMessage]:
        """What the station sends this hosted vehicle, given to its model; its answers."""
        return [hosted.packed(m) for m in hosted.model.handle(msg, now) if m.get_type() in KEPT]

    def slot(
        self, vehicles: Sequence[Tracked], tick: MAVLinkMessage | None, now: float
    ) -> list[Taken]:
        """The models decide together. Real time: from where their autopilots report being, and
        their states come back at once. Lockstep: those the tick asked, from their exact
        positions; their states come back from `service` once they are there."""
        models = [self.vehicles[vehicle.id] for vehicle in vehicles]
        if self.briefing.lockstep:
            for hosted in models:
                self._deliver(hosted, tick, now)
            chosen = [h for h in models if h.model.decision_owed]
        else:
            chosen = [h for h in models if h.vehicle.placed]
            for hosted in chosen:
                hosted.model.position = np.array(hosted.vehicle.placed, dtype=float)
        if not chosen:
            return []
        states = decide_together([h.model for h in chosen], now)
        taken = []
        for hosted, state in zip(chosen, states, strict=True):
            hosted.setpoint = hosted.model.position.copy()
            self._stream(hosted, now, force=True)
            if self.briefing.lockstep:
                hosted.waiting = hosted.packed(state)
            else:
                taken.append((hosted.vehicle.id, hosted.packed(state)))
        return taken

    def remind(self, vehicles: Sequence[Tracked], tick: MAVLinkMessage) -> None:
        """Nothing: a model's decision waits for its autopilot, not for the tick."""

    def service(self, now: float) -> list[Taken]:
        """Commands and setpoints due (the setpoint mode asked again if the vehicle left it); a
        model flies only while its handshake is done; lockstep decisions whose vehicle reached
        its setpoint."""
        taken = []
        for key, hosted in self.vehicles.items():
            vehicle, handshake = hosted.vehicle, hosted.handshake
            handshake.heartbeat(vehicle.custom_mode, vehicle.armed, vehicle.beat_s, now)
            handshake.climbed(vehicle.altitude, now)
            hosted.model.armed = handshake.done and not handshake.landing
            command = handshake.due(vehicle.sysid, now)
            if command is not None:
                self.networks.send(command, key)
            upload = hosted.fence.due(now) if hosted.fence is not None else None
            if upload is not None:
                self.networks.send(upload, key)
            streams = self.stream_on_ground or handshake.done
            if streams and handshake.failure is None and not handshake.landing:
                self._stream(hosted, now)
            if hosted.waiting is not None and _at(vehicle.placed, hosted.setpoint):
                taken.append((key, hosted.waiting))
                hosted.waiting = None
        return taken

    def _stream(self, hosted: Model, now: float, force: bool = False) -> None:
        if force or now - hosted.sent_s >= SETPOINT_PERIOD_S:
            x, y = (float(v) for v in hosted.setpoint)
            altitude = hosted.handshake.altitude
            setpoint = global_position_target(
                hosted.model.sysid, self.briefing.origin, x, y, altitude
            )
            self.networks.send(setpoint, hosted.vehicle.id)
            hosted.sent_s = now


def _at(position: tuple[float, float] | None, setpoint: np.ndarray) -> bool:
    return position is not None and math.dist(position, setpoint) <= AT_SETPOINT_M
