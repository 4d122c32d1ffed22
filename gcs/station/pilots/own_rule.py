"""The pilot of the vehicles that speak our dialect and run the follower rule themselves."""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass

from gcs.control.requests import Action
from gcs.station.messages import acknowledged
from gcs.station.pilots.handshake import takeoff_command
from gcs.station.pilots.pilot import ANSWER_TIMEOUT_S, Briefing, Pilot, Taken
from gcs.station.swarm import OWN_RULE, Tracked
from protocol.mavlink import MAVLinkMessage, VehicleId, dialect, network_of
from protocol.messages import FORCE_DISARM, command_long, stream_requests

AT_ALTITUDE_M = 0.01
"""A vehicle this close below its take-off's altitude is at it (GLOBAL_POSITION_INT's mm)."""
REQUEST_PERIOD_S = 1.0
"""Arming and state requests to a vehicle that has not answered are repeated this often, and an
operator's commands."""
OPERATOR_COMMANDS: dict[Action, tuple[int, tuple[float, ...]]] = {
    Action.HOLD: (dialect.MAV_CMD_DO_PAUSE_CONTINUE, (0.0,)),
    Action.RESUME: (dialect.MAV_CMD_DO_PAUSE_CONTINUE, (1.0,)),
    Action.LAND: (dialect.MAV_CMD_NAV_LAND, ()),
    Action.KILL: (dialect.MAV_CMD_COMPONENT_ARM_DISARM, (0.0, FORCE_DISARM)),
}
"""The COMMAND_LONG that carries out each of the operator's commands on one of our vehicles."""


@dataclass
class Asked:
    """An operator's command to a vehicle, repeated until its COMMAND_ACK or ANSWER_TIMEOUT_S."""

    message: MAVLinkMessage
    asked_s: float
    sent_s: float


class OwnRule(Pilot):
    """Orders, ticks and the states it senses go to the vehicle over the links; it decides. It
    also flies every vehicle of no kind yet (it may be one of ours: it is asked for a state)."""

    kind = OWN_RULE

    def __init__(self, briefing: Briefing, hosted_autopilots: Collection[int]) -> None:
        super().__init__(briefing)
        self._hosted_autopilots = hosted_autopilots
        self._asked: dict[VehicleId, float] = {}
        self._commanded: dict[VehicleId, Asked] = {}
        self._grounded: set[VehicleId] = set()
        """Told to land or stop: not armed again (until taken off, or lost and found anew)."""
        self._taking_off: set[VehicleId] = set()
        """Its take-off accepted: ready once it says it is in the air, at its altitude."""
        self._altitudes: dict[VehicleId, float] = {}
        """The altitude each was last told to take off to."""
        self._planar: set[VehicleId] = set()
        """It takes no take-off (NAV_TAKEOFF unsupported): it flies on the plane once armed."""

    def ask(self, vehicle: Tracked, now: float) -> None:
        """Arm it and take it off to its layer's altitude, and ask for a state if it sent none,
        every REQUEST_PERIOD_S until it is ready. A heartbeat naming an autopilot the station may
        host and no state yet: not armed, until its kind is known (its pilot arms it and checks
        the COMMAND_ACK), and asked for the telemetry a stock autopilot streams only when asked,
        until it reports a position."""
        if self.ready(vehicle) or vehicle.id in self._grounded:
            return
        if now - self._asked.get(vehicle.id, -math.inf) < REQUEST_PERIOD_S:
            return
        self._asked[vehicle.id] = now
        maybe_hosted = vehicle.autopilot in self._hosted_autopilots and vehicle.kind != OWN_RULE
        if not maybe_hosted:
            if not vehicle.armed:
                self._taking_off.discard(vehicle.id)
                self._command(vehicle, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            if vehicle.id not in self._taking_off | self._planar:
                self.networks.send(self._take_off_command(vehicle), vehicle.id)
        if maybe_hosted and vehicle.reported is None:
            for request in stream_requests(vehicle.sysid):
                self.networks.send(request, vehicle.id)
        if vehicle.state is None:
            state_id = dialect.MAVLINK_MSG_ID_FORMATION_STATE
            self._command(vehicle, dialect.MAV_CMD_REQUEST_MESSAGE, float(state_id))

    def _take_off_command(self, vehicle: Tracked, altitude: float | None = None) -> MAVLinkMessage:
        """NAV_TAKEOFF to altitude (default: its layer's), sent after its arming."""
        altitude = self.briefing.layers.of(vehicle.id) if altitude is None else altitude
        self._altitudes[vehicle.id] = altitude
        return takeoff_command(altitude).message(vehicle.sysid)

    def _command(self, vehicle: Tracked, command: int, param1: float) -> None:
        self.networks.send(command_long(vehicle.sysid, command, param1), vehicle.id)

    def drop(self, key: VehicleId) -> None:
        """Nothing to forget but what it was told: it was never adopted."""
        self._commanded.pop(key, None)
        self._grounded.discard(key)
        self._taking_off.discard(key)
        self._planar.discard(key)

    def act(self, vehicle: Tracked, action: Action, now: float) -> int:
        """DO_PAUSE_CONTINUE (hold, resume), NAV_LAND or a forced disarm (kill)."""
        number, params = OPERATOR_COMMANDS[action]
        if action in (Action.LAND, Action.KILL):
            self._grounded.add(vehicle.id)
        return self._tell(vehicle, command_long(vehicle.sysid, number, *params), now)

    def take_off(self, vehicle: Tracked, altitude: float, now: float) -> int:
        """Armed again and taken off to altitude; answered by the take-off's COMMAND_ACK."""
        self._grounded.discard(vehicle.id)
        self._taking_off.discard(vehicle.id)
        self._command(vehicle, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        return self._tell(vehicle, self._take_off_command(vehicle, altitude), now)

    def _tell(self, vehicle: Tracked, message: MAVLinkMessage, now: float) -> int:
        """Send an operator's command, again until it is answered (`service`)."""
        self._commanded[vehicle.id] = Asked(message, now, now)
        self.networks.send(message, vehicle.id)
        return message.command

    def landed(self, vehicle: Tracked) -> bool:
        return not vehicle.armed

    def heard(self, vehicle: Tracked, msg: MAVLinkMessage, now: float) -> None:
        """A COMMAND_ACK answers the operator's command (its result is the operator's to tell);
        the rest is the swarm's bookkeeping (its state, arming, setpoint echoes)."""
        if msg.get_type() != "COMMAND_ACK":
            return
        asked = self._commanded.get(vehicle.id)
        if asked and msg.command == asked.message.command:
            del self._commanded[vehicle.id]
        if msg.command == dialect.MAV_CMD_NAV_TAKEOFF:
            self._took_off(vehicle, msg.result)

    def _took_off(self, vehicle: Tracked, result: int) -> None:
        """Its take-off's answer: accepted, it is ready once its next landed state says it is in
        the air (the one before was from before the take-off); unsupported, it flies on the
        plane."""
        if result == dialect.MAV_RESULT_ACCEPTED:
            self._taking_off.add(vehicle.id)
            vehicle.landed_state = None
        elif result == dialect.MAV_RESULT_UNSUPPORTED:
            self._planar.add(vehicle.id)

    def service(self, now: float) -> list[Taken]:
        """The operator's commands not answered yet, again every REQUEST_PERIOD_S."""
        for key, asked in list(self._commanded.items()):
            if now - asked.asked_s >= ANSWER_TIMEOUT_S:
                del self._commanded[key]
            elif now - asked.sent_s >= REQUEST_PERIOD_S:
                asked.sent_s = now
                self.networks.send(asked.message, key)
        return []

    def ready(self, vehicle: Tracked) -> bool:
        """Armed, with a state, and in the air after its take-off (or on the plane): its landed
        state says so, and its altitude is its take-off's (a landed state from before the
        take-off, overtaken on a jittery link, may say IN_AIR; its altitude then is lower)."""
        if not (vehicle.armed and vehicle.state is not None):
            return False
        if vehicle.id in self._planar:
            return True
        altitude = vehicle.altitude
        return (
            vehicle.id in self._taking_off
            and vehicle.landed_state == dialect.MAV_LANDED_STATE_IN_AIR
            and altitude is not None
            and altitude >= self._altitudes.get(vehicle.id, 0.0) - AT_ALTITUDE_M
        )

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
