"""The station's geofence sent to a stock autopilot the MAVLink way (`FenceUpload`): the mission
protocol's upload with mission_type FENCE (MISSION_COUNT; the autopilot asks for each vertex with
MISSION_REQUEST_INT, or MISSION_REQUEST; MISSION_ITEM_INT of NAV_FENCE_POLYGON_VERTEX_INCLUSION;
its MISSION_ACK), then the parameters that enable it, each confirmed by its PARAM_VALUE. A step
not answered is sent again every RETRY_S.

Measured of the real ones: ArduCopter asks for every vertex with MISSION_REQUEST, takes
MISSION_ITEM_INT, and takes any PARAM_SET type (it casts); PX4 asks for the first with
MISSION_REQUEST and the rest with MISSION_REQUEST_INT, and ignores a PARAM_SET whose type is not
the parameter's: its integers go as INT32, their bits in the float (MAVLink's bytewise
encoding)."""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from protocol.geodetic import DEGREES_E7, Origin, to_geodetic
from protocol.mavlink import VEHICLE_COMPID, MAVLinkMessage, dialect
from vehicle_sim.fence import Fence

RETRY_S = 1.0
FENCE = dialect.MAV_MISSION_TYPE_FENCE
REQUESTS = ("MISSION_REQUEST_INT", "MISSION_REQUEST")
AGAIN = (
    dialect.MAV_MISSION_ERROR,
    dialect.MAV_MISSION_INVALID_SEQUENCE,
    dialect.MAV_MISSION_OPERATION_CANCELLED,
)
"""Refusals of an upload that was disturbed, not of the fence: it is sent again."""


class Param(NamedTuple):
    """A parameter to set: its name and value, and whether it is an integer sent bytewise."""

    name: str
    value: float
    bytewise_int: bool = False

    @property
    def wire(self) -> tuple[float, int]:
        """PARAM_SET's param_value and param_type."""
        if not self.bytewise_int:
            return self.value, dialect.MAV_PARAM_TYPE_REAL32
        bits = struct.unpack("<f", struct.pack("<i", int(self.value)))[0]
        return bits, dialect.MAV_PARAM_TYPE_INT32

    def message(self, sysid: int) -> MAVLinkMessage:
        """Its PARAM_SET to the vehicle."""
        value, kind = self.wire
        return dialect.MAVLink_param_set_message(
            sysid, VEHICLE_COMPID, self.name.encode(), value, kind
        )

    def confirmed_by(self, msg: MAVLinkMessage) -> bool:
        """Whether a PARAM_VALUE says it is set."""
        if msg.param_id != self.name:
            return False
        value, _ = self.wire
        if self.bytewise_int:
            return struct.pack("<f", msg.param_value) == struct.pack("<f", value)
        return math.isclose(msg.param_value, value, abs_tol=1e-3)


def fence_items(fence: Fence, origin: Origin, sysid: int) -> list[MAVLinkMessage]:
    """One MISSION_ITEM_INT per vertex of the polygon (param1: how many), in latitude and
    longitude around origin."""
    north, east = np.array(fence.vertices, dtype=float).T
    latitude, longitude, _ = to_geodetic(origin, north, east, np.zeros_like(north))
    count = len(fence.vertices)
    return [
        dialect.MAVLink_mission_item_int_message(
            sysid,
            VEHICLE_COMPID,
            seq,
            dialect.MAV_FRAME_GLOBAL,
            dialect.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            0,
            1,
            float(count),
            0.0,
            0.0,
            0.0,
            round(lat * DEGREES_E7),
            round(lon * DEGREES_E7),
            0.0,
            FENCE,
        )  # fmt: skip
        for seq, (lat, lon) in enumerate(zip(latitude.tolist(), longitude.tolist(), strict=True))
    ]


@dataclass
class FenceUpload:
    """One vehicle's fence on its way: its items, then its parameters (name, value) in order."""

    sysid: int
    items: list[MAVLinkMessage]
    params: list[Param]
    sent_s: float = -math.inf
    accepted: bool = False
    failure: str | None = None
    _confirmed: list[str] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.accepted and len(self._confirmed) == len(self.params)

    @property
    def waiting_for(self) -> str:
        return "the fence's upload" if not self.accepted else "the fence's parameters"

    def due(self, now: float) -> MAVLinkMessage | None:
        """What to send now: the count again, or the next parameter, every RETRY_S until
        answered."""
        if self.done or self.failure is not None or now - self.sent_s < RETRY_S:
            return None
        self.sent_s = now
        if not self.accepted:
            return dialect.MAVLink_mission_count_message(
                self.sysid, VEHICLE_COMPID, len(self.items), FENCE
            )
        return self.params[len(self._confirmed)].message(self.sysid)

    def heard(self, msg: MAVLinkMessage, now: float) -> MAVLinkMessage | None:
        """A frame from the vehicle: the item it asks for, else nothing to send."""
        kind = msg.get_type()
        if kind in REQUESTS and msg.mission_type == FENCE and not self.accepted:
            if 0 <= msg.seq < len(self.items):
                self.sent_s = now  # under way: the count is not sent again meanwhile
                return self.items[msg.seq]
        elif kind == "MISSION_ACK" and msg.mission_type == FENCE and not self.accepted:
            if msg.type == dialect.MAV_MISSION_ACCEPTED:
                self.accepted, self.sent_s = True, -math.inf
            elif msg.type not in AGAIN:
                entry = dialect.enums["MAV_MISSION_RESULT"].get(msg.type)
                self.failure = f"fence refused: {entry.name if entry else msg.type}"
        elif kind == "PARAM_VALUE" and self.accepted and not self.done:
            param = self.params[len(self._confirmed)]
            if param.confirmed_by(msg):
                self._confirmed.append(param.name)
                self.sent_s = -math.inf
        return None
