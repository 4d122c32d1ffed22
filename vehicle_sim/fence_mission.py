"""A stock autopilot's side of a geofence sent the MAVLink way (`FenceMission`), as the real ones
were measured to take it (docs/processes.md#real-autopilots): the mission protocol's upload with
mission_type FENCE (MISSION_COUNT; a MISSION_REQUEST per item, as ArduCopter asks, or the first
so and the rest as MISSION_REQUEST_INT, as PX4 asks; MISSION_ACK) of polygon inclusion vertices,
and the parameters that enable it, set by PARAM_SET and read by PARAM_REQUEST_READ, each
answered by PARAM_VALUE (PX4's integers bytewise: a PARAM_SET of another type is ignored). Pure:
the vehicle hands it the frames."""

from __future__ import annotations

import struct
from collections.abc import Mapping

import numpy as np

from protocol.errors import InputError
from protocol.geodetic import DEGREES_E7, Origin, to_local
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.messages import statustext
from vehicle_sim.fence import Fence

FENCE = dialect.MAV_MISSION_TYPE_FENCE
VERTEX = dialect.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
INT32 = dialect.MAV_PARAM_TYPE_INT32
REAL32 = dialect.MAV_PARAM_TYPE_REAL32

Reply = list[MAVLinkMessage]


class FenceMission:
    """params: its fence parameters' defaults, by name, with their types (MAV_PARAM_TYPE);
    bytewise: its integers travel as their bits in the float (PX4), else cast (ArduPilot);
    later_requests_int: it asks for items after the first with MISSION_REQUEST_INT (PX4)."""

    def __init__(
        self,
        params: Mapping[str, tuple[float, int]],
        bytewise: bool,
        later_requests_int: bool,
        origin: Origin,
    ) -> None:
        self.params = dict(params)
        self._bytewise, self._later_int, self._origin = bytewise, later_requests_int, origin
        self.fence: Fence | None = None
        """The polygon uploaded last (in the local plane), once whole and accepted."""
        self._expected = 0
        self._items: list[MAVLinkMessage] = []
        self._gcs = (0, 0)
        """Who uploads: its requests and acknowledgement go to that system and component."""

    def count(self, msg: MAVLinkMessage) -> Reply:
        """MISSION_COUNT: a fence of that many items begins (other mission types: not kept)."""
        if msg.mission_type != FENCE:
            return []
        self._expected, self._items = msg.count, []
        self._gcs = (msg.get_srcSystem(), msg.get_srcComponent())
        if msg.count == 0:
            self.fence = None
            return [self._ack(dialect.MAV_MISSION_ACCEPTED)]
        return [self._request(0)]

    def item(self, msg: MAVLinkMessage) -> Reply:
        """MISSION_ITEM_INT: the item asked for is kept, the next one asked for; once whole,
        the polygon is checked and taken (MISSION_ACK)."""
        if msg.mission_type != FENCE or msg.seq != len(self._items) or not self._expected:
            return []
        if msg.command != VERTEX:
            self._expected = 0
            return [self._ack(dialect.MAV_MISSION_UNSUPPORTED)]
        self._items.append(msg)
        if len(self._items) < self._expected:
            return [self._request(len(self._items))]
        self._expected = 0
        return self._take()

    def _take(self) -> Reply:
        latitude = np.array([i.x for i in self._items], dtype=float) / DEGREES_E7
        longitude = np.array([i.y for i in self._items], dtype=float) / DEGREES_E7
        north, east, _ = to_local(self._origin, latitude, longitude)
        try:
            self.fence = Fence(tuple(zip(north.tolist(), east.tolist(), strict=True)))
        except InputError as exc:
            return [self._ack(dialect.MAV_MISSION_INVALID), statustext(f"fence: {exc}")]
        return [self._ack(dialect.MAV_MISSION_ACCEPTED)]

    def param_set(self, msg: MAVLinkMessage) -> Reply:
        """PARAM_SET of one of its fence parameters: set, and answered with its PARAM_VALUE."""
        known = self.params.get(msg.param_id)
        if known is None:
            return []
        _, kind = known
        if self._bytewise and msg.param_type != kind:
            return []  # (measured: PX4 ignores it)
        value = msg.param_value
        if self._bytewise and kind == INT32:
            value = float(struct.unpack("<i", struct.pack("<f", value))[0])
        self.params[msg.param_id] = (float(value), kind)
        return [self._value(msg.param_id)]

    def param_read(self, msg: MAVLinkMessage) -> Reply:
        """PARAM_REQUEST_READ of one of its fence parameters, by name."""
        return [self._value(msg.param_id)] if msg.param_id in self.params else []

    def value(self, name: str) -> float:
        return self.params[name][0]

    def _value(self, name: str) -> MAVLinkMessage:
        value, kind = self.params[name]
        if kind == INT32 and self._bytewise:
            value = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        index = list(self.params).index(name)
        return dialect.MAVLink_param_value_message(
            name.encode(), value, kind, len(self.params), index
        )

    def _request(self, seq: int) -> MAVLinkMessage:
        if seq > 0 and self._later_int:
            return dialect.MAVLink_mission_request_int_message(*self._gcs, seq, FENCE)
        return dialect.MAVLink_mission_request_message(*self._gcs, seq, FENCE)

    def _ack(self, result: int) -> MAVLinkMessage:
        return dialect.MAVLink_mission_ack_message(*self._gcs, result, FENCE)
