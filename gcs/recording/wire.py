"""Byte layouts: the raw channel's messages (RAW_LAYOUT), and the records a recorder pipes to
its writer process (a PIPE_HEADER, then a payload)."""

from __future__ import annotations

import socket
import struct
from dataclasses import dataclass

from protocol.address import SockAddr

RAW_LAYOUT = """\
A raw message (channel /mavlink/raw, message encoding mavlink.raw) holds consecutive MAVLink
frames as they crossed the link, in the order the link saw them, each one an entry:

    u64 time        the frame's time, nanoseconds since the Unix epoch
    u8 flags        bit 0: sent by the GCS (tx), else received (rx);
                    bit 1: dropped by the link (malformed, unknown id, bad signature, ...);
                    bits 4-7: the station's network the frame crossed (0: its first or
                    only one; `formation gcs --listen` repeated)
    u16 length      length of the frame
    u8 n            length of the peer's address: 4 (IPv4) or 16 (IPv6)
    n bytes         the peer's address, network order (as inet_pton gives it)
    u16 port        the peer's UDP port
    length bytes    the frame, exactly as on the wire

Integers are little-endian. The message's log time (= publish time) is its first frame's time,
its sequence the index of its first frame in the recording.
"""
RAW_ENCODING = "mavlink.raw"
TX = 1
DROPPED = 2
NETWORK_SHIFT = 4


def frame_flags(direction: str, dropped: bool, network: int) -> int:
    """An entry's flags: direction ("tx" or "rx"), dropped, and the network (0..15)."""
    return (TX if direction == "tx" else 0) | (DROPPED if dropped else 0) | network << NETWORK_SHIFT


def network_of_flags(flags: int) -> int:
    """The network an entry's frame crossed."""
    return flags >> NETWORK_SHIFT


ENTRY = struct.Struct("<QBHB")
"""The start of an entry: time, flags, frame length, address length."""
PIPE_HEADER = struct.Struct("<BIQ")
"""A pipe record: kind (u8), payload length (u32), time in ns since the epoch (u64)."""
FRAME, EVENT, SCENE, START = 1, 2, 3, 4
"""Pipe record kinds: a frame (its entry without the time); JSON of an event, a scene, the
run's metadata."""

RAW_TOPIC = "/mavlink/raw"
EVENTS_TOPIC = "/events"
LOG_TOPIC = "/log"
SCENE_TOPIC = "/formation/scene"
SCENE_3D_TOPIC = "/scene"
FENCE_TOPIC = "/fence"
METADATA_NAME = "formation"

_PORT = struct.Struct("<H")


def encode_peer(peer: SockAddr) -> tuple[int, bytes]:
    """The address length, and the address and port, of a socket address as in an entry."""
    host = peer[0].partition("%")[0]
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    address = socket.inet_pton(family, host)
    return len(address), address + _PORT.pack(peer[1])


@dataclass(frozen=True, slots=True)
class RawFrame:
    """One frame of the raw channel."""

    time_ns: int
    flags: int
    peer: tuple[str, int]
    data: bytes

    @property
    def tx(self) -> bool:
        return bool(self.flags & TX)

    @property
    def dropped(self) -> bool:
        return bool(self.flags & DROPPED)


def parse_entries(
    payload: bytes, peers: dict[bytes, tuple[str, int]], start: int = 0
) -> list[RawFrame]:
    """The frames of a raw message (from byte start of payload); peers caches decoded addresses
    by their bytes. A cut-off entry raises ValueError."""
    frames, size, unpack = [], len(payload), ENTRY.unpack_from
    position = start
    while position < size:
        time_ns, flags, length, n = unpack(payload, position)
        peer_at = position + ENTRY.size
        data_at = peer_at + n + _PORT.size
        position = data_at + length
        if position > size:
            raise ValueError("a raw message ends inside a frame")
        key = payload[peer_at:data_at]
        peer = peers.get(key)
        if peer is None:
            peer = peers[key] = _peer(key)
        frames.append(RawFrame(time_ns, flags, peer, payload[data_at:position]))
    return frames


def _peer(key: bytes) -> tuple[str, int]:
    family = socket.AF_INET6 if len(key) == 18 else socket.AF_INET
    return socket.inet_ntop(family, key[:-2]), _PORT.unpack(key[-2:])[0]


def split_records(buffer: bytearray) -> list[tuple[int, int, bytes]]:
    """Take every complete pipe record (kind, time_ns, payload) off the front of buffer."""
    records, size, start = [], PIPE_HEADER.size, 0
    while len(buffer) - start >= size:
        kind, length, time_ns = PIPE_HEADER.unpack_from(buffer, start)
        end = start + size + length
        if end > len(buffer):
            break
        records.append((kind, time_ns, bytes(buffer[start + size : end])))
        start = end
    del buffer[:start]
    return records
