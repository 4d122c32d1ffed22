"""The follower rule hosted by the ground station for stock autopilots (PX4, ArduPilot), which
fly position setpoints and know nothing of our dialect (docs/processes.md, "Vehicle kinds").

Each hosted vehicle has a model in the station: a `vehicle_sim.vehicle.Vehicle`, the very logic
an own-rule vehicle runs, fed what the station would send that vehicle (its orders, its
neighbours' relayed states, ticks). Every slot the models of all hosted vehicles decide together
(`decide_together`: one call of `slot_moves`, the noise keyed by each one's id and the run's
seed, as the batch simulator draws it). The station sends each autopilot its model's new
position as a SET_POSITION_TARGET_LOCAL_NED, streamed every SETPOINT_PERIOD_S, and takes each
model's FORMATION_STATE (packed under the hosted vehicle's system id and network, signed with the
station's key if it signs) as if the vehicle had sent it, relaying it to its neighbours as any
other.

Positions: in real time a model starts each slot where its autopilot reports being; in lockstep
it keeps its exact float64 position, and its decision is released only once the autopilot
reports being within AT_SETPOINT_M of the setpoint, so the next tick waits for the flight.

Before flying, a `Handshake` arms the autopilot and switches it to its setpoint mode, each
COMMAND_LONG checked by its COMMAND_ACK, repeated every COMMAND_RETRY_S and given up after
COMMAND_TIMEOUT_S; setpoints (the vehicle's position) stream from arming on, so PX4 finds a
stream when asked for OFFBOARD.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from gcs.evaluation.report import SimParams
from gcs.station.swarm import Tracked, VehicleKind
from protocol.mavlink import VEHICLE_COMPID, MAVLinkMessage, dialect
from protocol.messages import position_target
from protocol.signing import keep_fresh, sign_outgoing
from vehicle_sim.common import Arena
from vehicle_sim.vehicle import Vehicle, VehicleConfig, decide_together

HostedMessage = tuple[int, MAVLinkMessage]
"""A message a hosted vehicle's model sent, with the vehicle's id."""

SETPOINT_PERIOD_S = 0.2
"""Setpoints are re-sent this often (5 Hz): PX4 leaves OFFBOARD below 2 Hz, and refuses to enter
it unless the latest setpoint is under 0.5 s old."""
AT_SETPOINT_M = 0.05
"""Lockstep: a hosted vehicle is at its setpoint within this distance (GLOBAL_POSITION_INT's
1e-7 degrees are 1.1 cm; LOCAL_POSITION_NED's float32, under a millimetre in the arena)."""
COMMAND_RETRY_S = 1.0
"""An unacknowledged (or temporarily rejected) command is sent again this often."""
COMMAND_TIMEOUT_S = 5.0
"""A command not accepted within this long is given up: the vehicle is left out."""

SETPOINT_MODES = {VehicleKind.PX4: (6.0, 0.0), VehicleKind.ARDUPILOT: (4.0, 0.0)}
"""DO_SET_MODE's param2 and param3 per kind: PX4's main mode OFFBOARD (6), ArduPilot's GUIDED."""
SETPOINT_CUSTOM_MODES = {VehicleKind.PX4: 6 << 16, VehicleKind.ARDUPILOT: 4}
"""Those modes as HEARTBEAT's custom_mode (PX4's px4_custom_mode.h: main mode in bits 16-23)."""
MODEL_ARENA = Arena((-1e7, -1e7), (1e7, 1e7))
"""A model refuses no setpoint its autopilot would take: the autopilot checks its own arena."""


@dataclass
class Command:
    """One COMMAND_LONG awaiting its COMMAND_ACK."""

    name: str
    command: int
    params: tuple[float, float, float]
    started_s: float
    sent_s: float = -math.inf

    def message(self, sysid: int) -> MAVLinkMessage:
        return dialect.MAVLink_command_long_message(
            sysid, VEHICLE_COMPID, self.command, 0, *self.params, 0, 0, 0, 0
        )


class Handshake:
    """Arm, then the setpoint mode of the vehicle's kind. `failure` says why it was given up."""

    def __init__(self, kind: VehicleKind, now: float) -> None:
        self.kind = kind
        arm = Command("arming", dialect.MAV_CMD_COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0), now)
        self._steps = [arm, self._mode_command(now)]
        self.failure: str | None = None
        self._accepted_s = math.inf
        """When the latest step was accepted."""

    def _mode_command(self, now: float) -> Command:
        custom = float(dialect.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
        main, sub = SETPOINT_MODES[self.kind]
        return Command("the setpoint mode", dialect.MAV_CMD_DO_SET_MODE, (custom, main, sub), now)

    def heartbeat(self, custom_mode: int | None, beat_s: float, now: float) -> None:
        """Done, but a HEARTBEAT sent since shows another mode (PX4 holds after 1 s without
        setpoints): ask for the setpoint mode again, with the same retries and timeout."""
        left = custom_mode is not None and custom_mode != SETPOINT_CUSTOM_MODES[self.kind]
        if self.done and beat_s > self._accepted_s and left:
            self._steps.append(self._mode_command(now))

    @property
    def done(self) -> bool:
        return not self._steps and self.failure is None

    def due(self, sysid: int, now: float) -> MAVLinkMessage | None:
        """The command to send now, if any; gives up one unanswered for COMMAND_TIMEOUT_S."""
        if not self._steps or self.failure is not None:
            return None
        step = self._steps[0]
        if now - step.started_s > COMMAND_TIMEOUT_S:
            self.failure = f"{step.name} not accepted within {COMMAND_TIMEOUT_S:g} s"
            return None
        if now - step.sent_s < COMMAND_RETRY_S:
            return None
        step.sent_s = now
        return step.message(sysid)

    def acknowledged(self, ack: MAVLinkMessage, now: float) -> None:
        """A COMMAND_ACK: accepted moves on (the next step starts its clock); temporarily
        rejected or in progress is tried again; any other result is a refusal."""
        if not self._steps or ack.command != self._steps[0].command:
            return
        step = self._steps[0]
        if ack.result == dialect.MAV_RESULT_ACCEPTED:
            self._steps.pop(0)
            self._accepted_s = now
            if self._steps:
                self._steps[0].started_s = now
        elif ack.result not in (
            dialect.MAV_RESULT_TEMPORARILY_REJECTED,
            dialect.MAV_RESULT_IN_PROGRESS,
        ):
            self.failure = f"{step.name} refused ({_result_name(ack.result)})"
        else:
            step.sent_s = min(step.sent_s, now - COMMAND_RETRY_S / 2)


def _result_name(result: int) -> str:
    names = dialect.enums["MAV_RESULT"]
    return names[result].name if result in names else str(result)


@dataclass
class Hosted:
    """One hosted vehicle: its model, handshake, the setpoint its autopilot flies, and (lockstep)
    a decision waiting for the autopilot to reach that setpoint."""

    model: Vehicle
    handshake: Handshake
    encoder: dialect.MAVLink
    setpoint: np.ndarray
    sent_s: float = -math.inf
    waiting: HostedMessage | None = None

    @property
    def key(self) -> int:
        """The hosted vehicle's id."""
        return self.model.config.vehicle_id

    def packed(self, msg: MAVLinkMessage) -> HostedMessage:
        """msg as the vehicle would have sent it: packed under its system id."""
        keep_fresh(self.encoder, time.time())
        msg.pack(self.encoder)
        self.encoder.seq = (self.encoder.seq + 1) % 256
        return self.key, msg


class Host:
    """The hosted vehicles of one station, by id. `send(id, msg)` puts a message on the link;
    the methods return the hosted vehicles' messages for the station to take as received.
    signing_key: the station's, which the models' states are signed with (None: unsigned)."""

    def __init__(
        self,
        sim: SimParams,
        seed: int,
        lockstep: bool,
        slot_rate: float,
        send: Callable[[int, MAVLinkMessage], None],
        signing_key: bytes | None = None,
    ) -> None:
        self.vehicles: dict[int, Hosted] = {}
        self._sim, self._seed, self._lockstep, self._slot_rate = sim, seed, lockstep, slot_rate
        self._send = send
        self._signing_key = signing_key

    def __contains__(self, key: int) -> bool:
        return key in self.vehicles

    def add(self, vehicle: Tracked, now: float) -> list[HostedMessage]:
        """Host a stock autopilot from where it reports being (a new model if it was hosted
        before and came back); returns its model's first state."""
        config = VehicleConfig(
            vehicle.sysid,
            vehicle.reported,
            arena=MODEL_ARENA,
            network=vehicle.network,
            seed=self._seed,
            rule=self._sim.rule,
            lockstep=self._lockstep,
            slot_rate=self._slot_rate,
        )
        model = Vehicle(config, now)
        encoder = dialect.MAVLink(None, srcSystem=vehicle.sysid, srcComponent=VEHICLE_COMPID)
        if self._signing_key is not None:
            sign_outgoing(encoder, self._signing_key, vehicle.network, time.time())
        hosted = Hosted(model, Handshake(vehicle.kind, now), encoder, model.position.copy())
        self.vehicles[vehicle.id] = hosted
        return [hosted.packed(model.last_state)]

    def remove(self, key: int) -> None:
        """Stop hosting a vehicle (it was lost): if it comes back it is hosted afresh."""
        self.vehicles.pop(key, None)

    def ready(self, key: int) -> bool:
        return self.vehicles[key].handshake.done

    def failures(self) -> dict[int, str]:
        return {s: h.handshake.failure for s, h in self.vehicles.items() if h.handshake.failure}

    def acknowledged(self, key: int, ack: MAVLinkMessage, now: float) -> None:
        self.vehicles[key].handshake.acknowledged(ack, now)

    def deliver(self, key: int, msg: MAVLinkMessage, now: float) -> list[HostedMessage]:
        """What the station sends this hosted vehicle, given to its model; its answers (states,
        setpoint echoes) come back."""
        hosted = self.vehicles[key]
        kept = ("FORMATION_STATE", "POSITION_TARGET_LOCAL_NED")
        replies = hosted.model.handle(msg, now)
        return [hosted.packed(m) for m in replies if m.get_type() in kept]

    def decide(
        self, keys: list[int], now: float, reported: dict[int, tuple[float, float]]
    ) -> list[HostedMessage]:
        """One slot of these hosted vehicles, decided together. Real time: from where they
        report being, and their states come back at once. Lockstep: those a tick asked, from
        their exact positions; their states come back from `service` once they are there."""
        if self._lockstep:
            chosen = [self.vehicles[k] for k in keys if self.vehicles[k].model.decision_owed]
        else:
            chosen = [self.vehicles[k] for k in keys if k in reported]
            for hosted in chosen:
                hosted.model.position = np.array(reported[hosted.key], dtype=float)
        if not chosen:
            return []
        states = decide_together([h.model for h in chosen], now)
        out = []
        for hosted, state in zip(chosen, states, strict=True):
            hosted.setpoint = hosted.model.position.copy()
            self._stream(hosted, now, force=True)
            if self._lockstep:
                hosted.waiting = hosted.packed(state)
            else:
                out.append(hosted.packed(state))
        return out

    def service(self, now: float, vehicles: Mapping[int, Tracked]) -> list[HostedMessage]:
        """Commands and setpoints due (the setpoint mode asked again if the vehicle left it); a
        model flies only while its handshake is done; lockstep decisions whose vehicle reached
        its setpoint."""
        out = []
        for key, hosted in self.vehicles.items():
            vehicle = vehicles[key]
            hosted.handshake.heartbeat(vehicle.custom_mode, vehicle.beat_s, now)
            hosted.model.armed = hosted.handshake.done
            command = hosted.handshake.due(vehicle.sysid, now)
            if command is not None:
                self._send(key, command)
            if hosted.handshake.failure is None:
                self._stream(hosted, now)
            if hosted.waiting is not None and _at(vehicle.reported, hosted.setpoint):
                out.append(hosted.waiting)
                hosted.waiting = None
        return out

    def _stream(self, hosted: Hosted, now: float, force: bool = False) -> None:
        if force or now - hosted.sent_s >= SETPOINT_PERIOD_S:
            x, y = (float(v) for v in hosted.setpoint)
            self._send(hosted.key, position_target(hosted.model.sysid, x, y))
            hosted.sent_s = now


def _at(position: tuple[float, float] | None, setpoint: np.ndarray) -> bool:
    return position is not None and math.dist(position, setpoint) <= AT_SETPOINT_M
