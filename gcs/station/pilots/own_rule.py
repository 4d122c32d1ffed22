"""The pilot of the vehicles that speak our dialect and run the follower rule themselves."""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence

from gcs.station.messages import acknowledged
from gcs.station.pilots.pilot import Briefing, Pilot, Taken
from gcs.station.swarm import OWN_RULE, Tracked
from protocol.mavlink import MAVLinkMessage, VehicleId, dialect, network_of
from protocol.messages import command_long, stream_requests

REQUEST_PERIOD_S = 1.0
"""Arming and state requests to a vehicle that has not answered are repeated this often."""


class OwnRule(Pilot):
    """Orders, ticks and the states it senses go to the vehicle over the links; it decides. It
    also flies every vehicle of no kind yet (it may be one of ours: it is asked for a state)."""

    kind = OWN_RULE

    def __init__(self, briefing: Briefing, hosted_autopilots: Collection[int]) -> None:
        super().__init__(briefing)
        self._hosted_autopilots = hosted_autopilots
        self._asked: dict[VehicleId, float] = {}

    def ask(self, vehicle: Tracked, now: float) -> None:
        """Arm it, and ask for a state if it sent none, every REQUEST_PERIOD_S until it answers.
        A heartbeat naming an autopilot the station may host and no state yet: not armed, until
        its kind is known (its pilot arms it and checks the COMMAND_ACK), and asked for the
        telemetry a stock autopilot streams only when asked, until it reports a position."""
        answered = vehicle.armed and vehicle.state is not None
        if answered or now - self._asked.get(vehicle.id, -math.inf) < REQUEST_PERIOD_S:
            return
        self._asked[vehicle.id] = now
        maybe_hosted = vehicle.autopilot in self._hosted_autopilots and vehicle.kind != OWN_RULE
        if not vehicle.armed and not maybe_hosted:
            self._command(vehicle, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        if maybe_hosted and vehicle.reported is None:
            for request in stream_requests(vehicle.sysid):
                self.networks.send(request, vehicle.id)
        if vehicle.state is None:
            state_id = dialect.MAVLINK_MSG_ID_FORMATION_STATE
            self._command(vehicle, dialect.MAV_CMD_REQUEST_MESSAGE, float(state_id))

    def _command(self, vehicle: Tracked, command: int, param1: float) -> None:
        self.networks.send(command_long(vehicle.sysid, command, param1), vehicle.id)

    def drop(self, key: VehicleId) -> None:
        """Nothing to forget: it was never adopted."""

    def heard(self, vehicle: Tracked, msg: MAVLinkMessage, now: float) -> None:
        """Nothing beyond the swarm's bookkeeping (its state, arming, setpoint echoes)."""

    def ready(self, vehicle: Tracked) -> bool:
        return vehicle.armed and vehicle.state is not None

    def acknowledged(self, vehicle: Tracked, order: MAVLinkMessage) -> bool:
        return acknowledged(vehicle, order)

    def order(self, vehicle: Tracked, order: MAVLinkMessage, now: float) -> list[Taken]:
        self.networks.send(order, vehicle.id)
        return []

    def relay(
        self, state: MAVLinkMessage, sender: VehicleId, receivers: Sequence[VehicleId], now: float
    ) -> None:
        """The state's exact bytes, held back to leave with the turn's other relays."""
        network = network_of(sender)[0]
        self.networks.forward(state, network=network, vehicles=receivers, hold=True)

    def slot(
        self, vehicles: Sequence[Tracked], tick: MAVLinkMessage | None, now: float
    ) -> list[Taken]:
        """Lockstep: the tick, packed once for all of them; in real time they keep their own
        clocks."""
        if tick is not None:
            flying = {vehicle.id for vehicle in vehicles}
            self.networks.broadcast(tick, exclude=self.networks.peers - flying)
        return []

    def remind(self, vehicles: Sequence[Tracked], tick: MAVLinkMessage) -> None:
        for vehicle in vehicles:
            if not vehicle.decided(tick.slot):
                self.networks.send(tick, vehicle.id)
