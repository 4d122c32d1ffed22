"""LiveView: the station's observer that serves the recording's channels to Foxglove, over the
Foxglove WebSocket protocol (foxglove-sdk's server), while the station flies.

The channels are the recording's (docs/recording.md), their messages the same bytes: the raw
frames, each system's decoded messages, events and their log lines, the scene as data, for the
3D panel and as each vehicle's location for the map. Serving costs the station little: a
message is encoded only for a channel a client subscribes to (Foxglove subscribes to what its
panels show), so a frame is decoded only if its decoded channel is watched, and the SDK sends
from threads of its own. Once the station is up, it offers the operator's commands as services
(offer_commands, services.py), for Foxglove's Service Call panels."""

from __future__ import annotations

import re
import threading
import time
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence

import foxglove
from foxglove.websocket import Capability, ServerListener

from gcs.live.services import ENCODING, Call, command_services
from gcs.recording import schemas
from gcs.recording.channels import (
    SCHEMAS,
    encode,
    event_messages,
    location_messages,
    location_topic,
    scene_messages,
    schema_of,
)
from gcs.recording.decoded import Decoder, Originals, topic
from gcs.recording.metadata import jsonable
from gcs.recording.recorder import FLUSH_BYTES, FLUSH_S
from gcs.recording.wire import (
    DROPPED,
    ENTRY,
    RAW_ENCODING,
    RAW_LAYOUT,
    RAW_TOPIC,
    SCENE_3D_TOPIC,
    SCENE_TOPIC,
    RawFrame,
    encode_peer,
    frame_flags,
    network_of_flags,
)
from protocol.address import SockAddr
from protocol.errors import InputError
from protocol.geodetic import DEFAULT_ORIGIN, Origin
from protocol.mavlink import MAVLinkMessage, dialect, frame_header, vehicle_id
from vehicle_sim.fence import Fence

Point = tuple[float, float]
NAME = "formation-gcs"
FLUSH_NS = round(FLUSH_S * 1e9)
"""A raw message holds the frames of at most this long (or FLUSH_BYTES), as in the recorder."""
LINGER_S = 1.0
"""The SDK's server drops what it has not sent yet when it stops."""
_OS_ERROR = re.compile(r"\s*\(os error \d+\)$")


class LiveView:
    """Serves on host:port (0: any free port; InputError if it cannot listen there). The
    station calls the Observer methods (times in seconds); a replay calls the ``*_at`` methods,
    which take the recording's times in ns so that it serves the recorded messages exactly.
    origin: the station's, around which the vehicles' locations are given; fence: the station's,
    drawn in the scene and on the map."""

    def __init__(
        self,
        host: str,
        port: int,
        frames: Iterable[RawFrame] = (),
        *,
        origin: Origin = DEFAULT_ORIGIN,
        fence: Fence | None = None,
        vehicles: Iterable[int] = (),
    ) -> None:
        """frames and vehicles: a recording's, whose decoded and location channels are made
        before the server starts, so that a client sees every topic from the start."""
        self._context = foxglove.Context()
        self._origin = origin
        self._fence = fence
        self._json = {name: self._json_channel(name) for name in SCHEMAS}
        self._locations: dict[int, foxglove.Channel] = {}
        self._raw = foxglove.Channel(
            RAW_TOPIC,
            message_encoding=RAW_ENCODING,
            schema=foxglove.Schema(
                name=RAW_ENCODING, encoding=RAW_ENCODING, data=RAW_LAYOUT.encode()
            ),
            metadata={"dialect": dialect.DIALECT},
            context=self._context,
        )
        self._decoded: dict[tuple[int, int], foxglove.Channel | None] = {}
        self._by_header: dict[tuple[int, int, int, int], foxglove.Channel | None] = {}
        """The same channels by the header bytes that name them (a faster key)."""
        for frame in frames:
            if not frame.dropped:
                self._decoded_channel(frame.data, network_of_flags(frame.flags))
        self._subscriptions = _Subscriptions({channel.id() for channel in self._json.values()})
        for vehicle in vehicles:
            self._location_channel(vehicle)
        try:
            self._server = foxglove.start_server(
                name=NAME,
                host=host,
                port=port,
                context=self._context,
                server_listener=self._subscriptions,
                capabilities=[Capability.Services],  # services can only be added if it has it
                supported_encodings=[ENCODING],  # Foxglove calls services only in one of these
            )
        except RuntimeError as exc:
            reason = _reason(exc)
            raise InputError(f"cannot serve Foxglove on {host}:{port}: {reason}") from None
        self.url = f"ws://{f'[{host}]' if ':' in host else host}:{self._server.port}"
        self._originals = Originals()
        self._decoder = Decoder()
        self._peers: dict[SockAddr, tuple[int, bytes]] = {}
        self._batch = bytearray()
        self._batch_ns = 0
        self._closed = False

    def wait_for_subscriptions(self, count: int = 1, timeout: float | None = None) -> bool:
        """Whether clients hold count subscriptions, waiting up to timeout (None: for ever)."""
        with self._subscriptions.changed:
            return self._subscriptions.changed.wait_for(
                lambda: self._subscriptions.count >= count, timeout
            )

    def offer_commands(self, call: Call, names: Iterable[str]) -> None:
        """Offer each command as a service, /formation/<name> (services.py), answered by call;
        once, while the server runs (clients already connected are told of them)."""
        self._server.add_services(command_services(call, names))

    # -- the station's Observer ----------------------------------------------------------------

    def frame(
        self,
        direction: str,
        time_s: float,
        peer: SockAddr,
        raw: bytes,
        msg: MAVLinkMessage | None,
        network: int = 0,
    ) -> None:
        if self._subscriptions.frames_watched:
            flags = frame_flags(direction, msg is None, network)
            self.frame_at(int(time_s * 1e9), flags, peer, raw)
        elif msg is not None and not self._closed:
            self._decoded_channel(raw, network)  # advertised, in case a client wants it

    def event(self, time_s: float, kind: str, data: Mapping[str, object]) -> None:
        self.event_at(int(time_s * 1e9), kind, data)

    def scene(
        self,
        time_s: float,
        positions: Mapping[int, Point],
        goals: Mapping[int, Point],
        slots: Sequence[Point],
        references: Mapping[int, int],
        altitudes: Mapping[int, float],
    ) -> None:
        self.scene_at(int(time_s * 1e9), positions, goals, slots, references, altitudes)

    def close(self) -> None:
        """Serve the frames still gathered, give a watching client LINGER_S to take what was
        sent, then stop the server."""
        if not self._closed:
            self._flush_raw()
            self._closed = True
            if self._subscriptions.count:
                time.sleep(LINGER_S)
            self._server.stop()

    # -- at a recording's times ----------------------------------------------------------------

    def frame_at(self, time_ns: int, flags: int, peer: SockAddr, data: bytes) -> None:
        """A frame with the flags of the raw channel (wire.TX, wire.DROPPED)."""
        if self._closed:
            return
        if self._raw.has_sinks():
            self._add_raw(time_ns, flags, peer, data)
        if flags & DROPPED:
            return
        channel = self._decoded_channel(data, network_of_flags(flags))
        # Only a watched channel's frames go to Originals: a relay follows its original on the
        # same channel, and the copies of a broadcast follow one another.
        if channel is not None and channel.has_sinks() and self._originals(time_ns, flags, data):
            decoded = self._decoder.json(data)
            if decoded is not None:
                channel.log(decoded[1], log_time=time_ns)

    def event_at(self, time_ns: int, kind: str, data: Mapping[str, object]) -> None:
        if not self._closed:
            for name, document in event_messages(time_ns, kind, jsonable(data)):
                self._log(name, time_ns, document)

    def scene_at(
        self,
        time_ns: int,
        positions: Mapping[int, Point],
        goals: Mapping[int, Point],
        slots: Sequence[Point],
        references: Mapping[int, int],
        altitudes: Mapping[int, float],
    ) -> None:
        if self._closed:
            return
        self._flush_raw()
        if self._json[SCENE_TOPIC].has_sinks() or self._json[SCENE_3D_TOPIC].has_sinks():
            scene = scene_messages(
                time_ns, positions, goals, slots, references, altitudes, self._fence, self._origin
            )
            for name, document in scene:
                self._log(name, time_ns, jsonable(document))
        located = [self._location_channel(vehicle).has_sinks() for vehicle in positions]
        if any(located):
            for name, document in location_messages(time_ns, positions, self._origin, altitudes):
                self._log(name, time_ns, document)

    # -- channels ------------------------------------------------------------------------------

    def _json_channel(self, name: str, schema: dict | None = None) -> foxglove.Channel:
        """A JSON channel with the jsonschema the recording gives it (schema_of's unless told)."""
        schema = schema or schema_of(name)
        return foxglove.Channel(
            name,
            message_encoding="json",
            schema=foxglove.Schema(
                name=schema["title"], encoding="jsonschema", data=schemas.encode(schema)
            ),
            context=self._context,
        )

    def _decoded_channel(self, data: bytes, network: int) -> foxglove.Channel | None:
        """The decoded channel of a frame's source system (in its network) and message type
        (None: an unknown type), made the first time."""
        header = frame_header(data)
        seen = (network, header.system_id, header.component_id, header.msgid)
        channel = self._by_header.get(seen, _UNSEEN)
        if channel is _UNSEEN:
            key = (vehicle_id(network, header.system_id), header.msgid)
            if key not in self._decoded:
                self._decoded[key] = self._new_decoded_channel(*key)
            channel = self._by_header[seen] = self._decoded[key]
        return channel

    def _new_decoded_channel(self, system_id: int, msgid: int) -> foxglove.Channel | None:
        cls = dialect.mavlink_map.get(msgid)
        if cls is None:
            return None
        return self._json_channel(topic(system_id, cls.msgname), schemas.message_schema(cls))

    def _location_channel(self, vehicle: int) -> foxglove.Channel:
        """A vehicle's location channel, made (and counted as one of events and scenes) the
        first time."""
        channel = self._locations.get(vehicle)
        if channel is None:
            topic_ = location_topic(vehicle)
            channel = self._locations[vehicle] = self._json[topic_] = self._json_channel(topic_)
            self._subscriptions.add_json_channel(channel.id())
        return channel

    def _log(self, name: str, time_ns: int, document: object) -> None:
        channel = self._json[name]
        if channel.has_sinks():
            channel.log(encode(document), log_time=time_ns)

    def _add_raw(self, time_ns: int, flags: int, peer: SockAddr, data: bytes) -> None:
        """Gather an entry of the raw channel (wire.RAW_LAYOUT); serve them as one message every
        FLUSH_NS or FLUSH_BYTES."""
        n, address = self._peers.get(peer) or self._peers.setdefault(peer, encode_peer(peer))
        if not self._batch:
            self._batch_ns = time_ns
        self._batch += ENTRY.pack(time_ns, flags, len(data), n) + address + data
        if len(self._batch) >= FLUSH_BYTES or time_ns - self._batch_ns >= FLUSH_NS:
            self._flush_raw()

    def _flush_raw(self) -> None:
        if self._batch:
            self._raw.log(bytes(self._batch), log_time=self._batch_ns)
            self._batch.clear()


_UNSEEN = object()


class _Subscriptions(ServerListener):
    """The server's listener (called from its threads): the subscriptions clients hold, and
    whether one is to a channel of frames (any but the JSON channels of events and scenes)."""

    def __init__(self, json_channels: set[int]) -> None:
        self._json_channels = json_channels
        self._held: Counter[int] = Counter()
        self.count = 0
        self.frames_watched = False
        self.changed = threading.Condition()

    def on_subscribe(self, client, channel) -> None:
        self._change(channel.id, 1)

    def on_unsubscribe(self, client, channel) -> None:
        self._change(channel.id, -1)

    def add_json_channel(self, channel_id: int) -> None:
        """One more channel of events and scenes (a client may have subscribed already)."""
        with self.changed:
            self._json_channels.add(channel_id)
            self._recount()

    def _change(self, channel_id: int, change: int) -> None:
        with self.changed:
            self._held[channel_id] += change
            self._held = +self._held  # drops channels no longer held
            self._recount()

    def _recount(self) -> None:
        self.count = self._held.total()
        self.frames_watched = any(c not in self._json_channels for c in self._held)
        self.changed.notify_all()


def _reason(exc: RuntimeError) -> str:
    """The OS's words in the SDK's error ("FoxgloveError: Failed to bind port: Address already
    in use (os error 98)" gives "address already in use")."""
    reason = _OS_ERROR.sub("", str(exc).rsplit(": ", 1)[-1])
    return reason[:1].lower() + reason[1:]
