"""What the ground station knows of each vehicle it heard: found, armed, lost, its kind, its
latest FORMATION_STATE, reported position and confirmed setpoint, and the frames missing from its
sequence numbers.

A vehicle that sends a FORMATION_STATE runs the follower rule itself (ours announce one on start
and answer REQUEST_MESSAGE for it): its kind is OWN_RULE. Other kinds are recognised by their
pilots (`gcs.station.pilots`); a vehicle of no kind yet waits for its first state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum
from typing import NewType

import numpy as np

from protocol.geodetic import DEFAULT_ORIGIN, DEGREES_E7, MM, Origin, to_local
from protocol.mavlink import (
    MAVLinkMessage,
    StateFlag,
    VehicleId,
    dialect,
    is_vehicle_sysid,
    network_of,
    vehicle_id,
)
from protocol.messages import STATUSTEXT_BYTES

DEAF_GRACE_S = 0.5
"""A turn may keep the station from its sockets this long and count as listening; longer, the
time is not counted as the vehicles' silence (docs/faults.md)."""
SAME_ORIGIN_M = 0.05
"""LOCAL_POSITION_NED this close to GLOBAL_POSITION_INT (whose 1e-7 degrees are 1.1 cm) is around
the station's origin."""

VehicleKind = NewType("VehicleKind", str)
"""Who runs a vehicle's follower rule, by the name its pilot gives it (`Pilot.kind`)."""
OWN_RULE = VehicleKind("own rule")
"""It speaks our dialect and runs the rule itself."""


class Heard(StrEnum):
    """What a frame told the swarm beyond its bookkeeping (`Swarm.heard`): a vehicle found, or a
    state refused (why, as the refusal's reason reads)."""

    FOUND = "found"
    """A vehicle's first heartbeat, or its first frame after it was lost."""
    UNKNOWN = "from an unknown system"
    NOT_FINITE = "not finite"
    OTHER_NETWORK = "naming another network"
    """A state whose `network` is not the one it came in on: relayed, it would pass for another
    vehicle's (a vehicle started with the wrong --network)."""


@dataclass
class Tracked:
    """One vehicle, by swarm-wide id (`protocol.mavlink.vehicle_id`: its network and system id).
    state: its latest FORMATION_STATE; target: the (x, y) of its latest
    POSITION_TARGET_LOCAL_NED, the setpoint it confirmed; found_s: when it was heard first since
    it was found (again); losses: how often it was lost; autopilot, custom_mode: its latest
    HEARTBEAT's, heard at beat_s; kind: who runs its rule (None: not known yet); local,
    geodetic: its latest LOCAL_POSITION_NED and GLOBAL_POSITION_INT as (x, y) in the station's
    local plane; altitude: metres above its home (GLOBAL_POSITION_INT's relative_alt); battery:
    its charge left, per cent (SYS_STATUS's or BATTERY_STATUS's battery_remaining; None: not
    reported)."""

    id: VehicleId
    heard_s: float
    found_s: float
    armed: bool = False
    lost: bool = False
    state: MAVLinkMessage | None = None
    target: tuple[float, float] | None = None
    seq: int | None = None
    missing_frames: int = 0
    losses: int = 0
    autopilot: int | None = None
    custom_mode: int | None = None
    beat_s: float = -math.inf
    kind: VehicleKind | None = None
    local: tuple[float, float] | None = None
    geodetic: tuple[float, float] | None = None
    altitude: float | None = None
    landed_state: int | None = None
    """Its latest EXTENDED_SYS_STATE's MAV_LANDED_STATE."""
    battery: int | None = None
    warning: str | None = None
    """Its latest STATUSTEXT of severity WARNING or worse (why it refuses, as it says it)."""
    chunks: dict[int, str] = field(default_factory=dict)
    """The STATUSTEXTs it is sending in chunks, by id, so far."""
    before_loss: MAVLinkMessage | None = None
    """Its last state before it was lost, if it was heard again since and has sent none yet."""

    def statustext(self, msg: MAVLinkMessage) -> str | None:
        """A STATUSTEXT's text once whole (None while chunks are missing): a text over 50 bytes
        comes in chunks of one id, the last one shorter (PX4 sends them)."""
        text = msg.text
        if msg.id:
            text = self.chunks.pop(msg.id, "") + text
            if len(msg.text.encode()) >= STATUSTEXT_BYTES:
                self.chunks[msg.id] = text
                return None
        text = text.strip()
        if msg.severity <= dialect.MAV_SEVERITY_WARNING:
            self.warning = text
        return text

    @property
    def network(self) -> int:
        return network_of(self.id)[0]

    @property
    def sysid(self) -> int:
        return network_of(self.id)[1]

    @property
    def reported(self) -> tuple[float, float] | None:
        """Where its telemetry says it is: GLOBAL_POSITION_INT in the station's plane if it sends
        it, else LOCAL_POSITION_NED (whose origin is the autopilot's own: a real PX4's is where
        its EKF started, not the station's; hosted ones go by `geodetic` alone)."""
        return self.geodetic or self.local

    @property
    def placed(self) -> tuple[float, float] | None:
        """Where a stock autopilot is: its GLOBAL_POSITION_INT, or its LOCAL_POSITION_NED where
        the two agree within SAME_ORIGIN_M (its local origin is the station's, as a plain
        vehicle's: exact to float32) - a real PX4's is its own EKF origin."""
        local, geodetic = self.local, self.geodetic
        if (
            local is not None
            and geodetic is not None
            and math.dist(local, geodetic) <= SAME_ORIGIN_M
        ):
            return local
        return geodetic

    @property
    def position(self) -> tuple[float, float]:
        """Where it is for the next decision: its latest state's next position (a vehicle lost
        and heard again: where it was when lost, until its next state)."""
        state = self.state or self.before_loss
        return (state.next_x, state.next_y)

    def decided(self, slot: int) -> bool:
        """Whether its latest state is its decision for `slot`."""
        state = self.state
        return state is not None and state.slot == slot and not is_pending(state)

    def settled(self) -> bool:
        state = self.state
        return state is not None and bool(state.flags & StateFlag.SETTLED) and not is_pending(state)

    def holding(self) -> bool:
        """Whether its latest state says it holds in its failsafe (GCS or setpoints silent)."""
        return self.state is not None and bool(self.state.flags & StateFlag.FAILSAFE)


def _finite_pair(x: float, y: float) -> tuple[float, float] | None:
    return (x, y) if math.isfinite(x) and math.isfinite(y) else None


def is_pending(state: MAVLinkMessage) -> bool:
    """Whether a FORMATION_STATE announces a goal with no move decided for it yet."""
    return bool(state.flags & StateFlag.PENDING)


def is_vehicle_heartbeat(msg: MAVLinkMessage) -> bool:
    return (
        msg.get_type() == "HEARTBEAT"
        and is_vehicle_sysid(msg.get_srcSystem())
        and msg.type != dialect.MAV_TYPE_GCS
    )


class Swarm:
    """The vehicles heard so far by swarm-wide id; the station asks it and feeds it frames."""

    def __init__(self, origin: Origin = DEFAULT_ORIGIN) -> None:
        self.vehicles: dict[VehicleId, Tracked] = {}
        self.origin = origin

    def heard(
        self, msg: MAVLinkMessage, now: float, network: int = 0
    ) -> tuple[Heard | None, Tracked | None]:
        """Bookkeeping for one accepted frame (from `network`), and the news: FOUND for a
        vehicle's first heartbeat, or its first frame after it was lost (its old state, position
        and kind are then forgotten); a refusal for a state it will not use, else None; with the
        vehicle it came from, if known."""
        key = vehicle_id(network, msg.get_srcSystem())
        vehicle = self.vehicles.get(key)
        news = None
        if vehicle is None:
            if not is_vehicle_heartbeat(msg):
                return (Heard.UNKNOWN if msg.get_type() == "FORMATION_STATE" else None), None
            vehicle = self.vehicles[key] = Tracked(key, now, now)
            news = Heard.FOUND
        elif vehicle.lost:
            vehicle.lost, vehicle.found_s = False, now
            vehicle.before_loss = vehicle.state or vehicle.before_loss
            vehicle.state = vehicle.target = vehicle.seq = None
            vehicle.local = vehicle.geodetic = vehicle.altitude = vehicle.kind = None
            vehicle.landed_state = None
            news = Heard.FOUND
        self._count_sequence(vehicle, msg.get_seq())
        vehicle.heard_s = now
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            vehicle.armed = bool(msg.base_mode & dialect.MAV_MODE_FLAG_SAFETY_ARMED)
            vehicle.autopilot, vehicle.custom_mode = msg.autopilot, msg.custom_mode
            vehicle.beat_s = now
        elif kind == "LOCAL_POSITION_NED":
            vehicle.local = _finite_pair(msg.x, msg.y) or vehicle.local
        elif kind == "GLOBAL_POSITION_INT":
            vehicle.geodetic = self._geodetic(msg) or vehicle.geodetic
            if vehicle.geodetic is not None:
                vehicle.altitude = msg.relative_alt / MM
        elif kind == "EXTENDED_SYS_STATE":
            vehicle.landed_state = msg.landed_state
        elif kind in ("SYS_STATUS", "BATTERY_STATUS"):
            if 0 <= msg.battery_remaining <= 100:  # -1: not measured
                vehicle.battery = msg.battery_remaining
        elif kind == "COMMAND_ACK":
            if (
                msg.command == dialect.MAV_CMD_COMPONENT_ARM_DISARM
                and msg.result == dialect.MAV_RESULT_ACCEPTED
            ):
                vehicle.armed = True
        elif kind == "POSITION_TARGET_LOCAL_NED":
            vehicle.target = (msg.x, msg.y)
        elif kind == "FORMATION_STATE":
            if not all(math.isfinite(v) for v in (msg.x, msg.y, msg.next_x, msg.next_y)):
                return Heard.NOT_FINITE, vehicle
            if msg.network != network:
                return Heard.OTHER_NETWORK, vehicle
            vehicle.state = msg
            vehicle.kind = OWN_RULE
        return news, vehicle

    def taken(self, key: VehicleId, state: MAVLinkMessage) -> Tracked:
        """A FORMATION_STATE the station's pilot made for vehicle `key` (a hosted model's),
        taken as the vehicle's own."""
        vehicle = self.vehicles[key]
        vehicle.state = state
        return vehicle

    def _geodetic(self, msg: MAVLinkMessage) -> tuple[float, float] | None:
        """GLOBAL_POSITION_INT's latitude and longitude in the station's local plane (None for
        0, 0: ArduCopter's until its EKF has an origin, measured)."""
        latitude, longitude = msg.lat / DEGREES_E7, msg.lon / DEGREES_E7
        unknown = msg.lat == 0 and msg.lon == 0
        if unknown or not (-90.0 <= latitude <= 90.0 and -180.0 <= longitude <= 180.0):
            return None
        north, east, _ = to_local(self.origin, latitude, longitude)
        return _finite_pair(float(north), float(east))

    @staticmethod
    def _count_sequence(vehicle: Tracked, seq: int) -> None:
        if vehicle.seq is not None:
            vehicle.missing_frames += (seq - vehicle.seq - 1) % 256
        vehicle.seq = seq

    def newly_lost(self, now: float, after_s: float) -> list[Tracked]:
        """Vehicles silent for more than after_s, each reported once."""
        lost = [v for v in self.vehicles.values() if not v.lost and now - v.heard_s > after_s]
        for vehicle in lost:
            vehicle.lost = True
            vehicle.losses += 1
        return lost

    def not_listened(self, seconds: float) -> None:
        """The station did not read its sockets for this long (frames to handle, a long plan, a
        stall, a pause): beyond DEAF_GRACE_S, no vehicle was silent meanwhile. The frames that
        queued are read before the vehicles' silence reaches a loss again."""
        if seconds > DEAF_GRACE_S:
            for vehicle in self.vehicles.values():
                vehicle.heard_s += seconds - DEAF_GRACE_S
                vehicle.beat_s += seconds - DEAF_GRACE_S

    def present(self) -> list[VehicleId]:
        """Ids of the vehicles not lost, ascending."""
        return sorted(s for s, v in self.vehicles.items() if not v.lost)

    def positions(self, ids: list[VehicleId]) -> np.ndarray:
        """Reported positions (n, 2) of these vehicles, float32 values as float64."""
        return np.array([self.vehicles[s].position for s in ids], dtype=float)
