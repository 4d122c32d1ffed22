"""The one place the project imports MAVLink from: the formation dialect, sent as MAVLink 2 only
(MAVLink 1 frames are read, as ArduPilot's first ones may be), and conventions.

``MAVLINK20`` is set before anything imports ``pymavlink.mavutil`` (which reads it once, on first
import). Everyone else writes ``from protocol.mavlink import dialect`` and uses its message
classes, e.g. ``dialect.MAVLink_formation_tick_message(slot=7, phase=1)``.
"""

import os
import sys
from enum import IntFlag
from typing import NamedTuple, NewType

os.environ["MAVLINK20"] = "1"

from protocol.generated import formation as dialect  # noqa: E402

_mavutil = sys.modules.get("pymavlink.mavutil")
if _mavutil is not None and _mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
    raise ImportError(
        "pymavlink.mavutil was imported before protocol.mavlink and chose MAVLink 1; "
        "import protocol.mavlink first"
    )

MAVLinkMessage = dialect.MAVLink_message
"""Base class of every decoded or to-be-sent message."""

GCS_SYSID = 255
GCS_COMPID = dialect.MAV_COMP_ID_MISSIONPLANNER
VEHICLE_COMPID = dialect.MAV_COMP_ID_AUTOPILOT1
VEHICLE_SYSIDS = range(1, 251)
"""System ids a simulated vehicle may use (1..250)."""
MAX_NETWORKS = 16
"""MAVLink networks one ground station serves (`--listen` repeated), 250 vehicles each."""

HEARTBEAT_PERIOD_S = 1.0
LOST_AFTER_S = 5.0
"""A peer silent for this long is lost (Skybrush's 5 s)."""

DEFAULT_SLOT_RATE = 6.0
"""Real-time slots per second: the paper scenario's ~290 slots take under a minute (a larger
swarm's default is lower, `vehicle_sim.rates.slot_rate_for`)."""
MAX_SLOT_RATE = 100.0
"""The fastest slot clock a vehicle takes from FORMATION_CLOCK."""
DEFAULT_TELEMETRY_RATE = 10.0
"""LOCAL_POSITION_NED per second from a simulated vehicle."""

TYPE_MASK_POSITION_ONLY = 3576
"""SET_POSITION_TARGET_LOCAL_NED.type_mask: use x, y, z only (ArduPilot's position-only mask)."""
TYPE_MASK_POSITION_YAW = 2552
"""SET_POSITION_TARGET_LOCAL_NED.type_mask: use x, y, z and yaw (MAVSDK's offboard mask)."""


def is_vehicle_sysid(sysid: int) -> bool:
    """Whether sysid is in the range reserved for vehicles."""
    return sysid in VEHICLE_SYSIDS


VehicleId = NewType("VehicleId", int)
"""A system's swarm-wide id (`vehicle_id`), not to be mixed with a robot's index in a plan."""


def vehicle_id(network: int, sysid: int) -> VehicleId:
    """A system's swarm-wide id, (network, system id) as one number: 256 × network + system id,
    so in the first network (the only one of a swarm of up to 250) it is the system id."""
    return VehicleId(network << 8 | sysid)


def network_of(vehicle: VehicleId) -> tuple[int, int]:
    """The (network, system id) of a swarm-wide id."""
    return vehicle >> 8, vehicle & 0xFF


def vehicle_name(vehicle: VehicleId) -> str:
    """A swarm-wide id as people read it: the system id, "NETWORK:SYSID" beyond the first."""
    network, sysid = network_of(vehicle)
    return f"{network}:{sysid}" if network else str(sysid)


class FrameHeader(NamedTuple):
    """What the header of a MAVLink frame says, and its payload."""

    system_id: int
    component_id: int
    sequence: int
    msgid: int
    payload: bytes
    signed: bool


def frame_header(data: bytes) -> FrameHeader:
    """The header of a whole MAVLink 2 or MAVLink 1 frame (one the link accepted)."""
    if data[0] == dialect.PROTOCOL_MARKER_V1:
        return FrameHeader(data[3], data[4], data[2], data[5], data[6 : 6 + data[1]], False)
    msgid = data[7] | data[8] << 8 | data[9] << 16
    signed = bool(data[2] & dialect.MAVLINK_IFLAG_SIGNED)
    return FrameHeader(data[5], data[6], data[4], msgid, data[10 : 10 + data[1]], signed)


def frame_source(data: bytes) -> int:
    """The source system id of a whole MAVLink 2 or MAVLink 1 frame."""
    return data[3] if data[0] == dialect.PROTOCOL_MARKER_V1 else data[5]


class StateFlag(IntFlag):
    """FORMATION_STATE.flags (the dialect's FORMATION_STATE_FLAGS)."""

    HAS_GOAL = dialect.FORMATION_STATE_FLAGS_HAS_GOAL
    SETTLED = dialect.FORMATION_STATE_FLAGS_SETTLED
    WAITING = dialect.FORMATION_STATE_FLAGS_WAITING
    REFERENCE_STALE = dialect.FORMATION_STATE_FLAGS_REFERENCE_STALE
    PENDING = dialect.FORMATION_STATE_FLAGS_PENDING
    FAILSAFE = dialect.FORMATION_STATE_FLAGS_FAILSAFE
    PAUSED = dialect.FORMATION_STATE_FLAGS_PAUSED
