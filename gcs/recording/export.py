"""A recording's traffic as another ground station would see it: a .tlog, or UDP re-sent live."""

from __future__ import annotations

import socket
import struct
import time
from collections.abc import Iterable
from pathlib import Path

from gcs.recording.decoded import Originals
from gcs.recording.wire import RawFrame, network_of_flags
from protocol.address import parse_endpoint, resolve
from protocol.errors import InputError, LinkError

_TLOG_TIME = struct.Struct(">Q")


def originals(frames: Iterable[RawFrame]) -> list[RawFrame]:
    """Every frame the GCS accepted and every frame it sent itself, each once: what a router in
    the GCS's place would have heard (relays and refused input are left out)."""
    keep = Originals()
    return [f for f in frames if keep(f.time_ns, f.flags, f.data)]


def of_network(frames: list[RawFrame], network: int | None) -> list[RawFrame]:
    """The frames that crossed one of the station's networks (None: there must be only one, as
    one MAVLink stream cannot hold two networks' overlapping system ids)."""
    networks = sorted({network_of_flags(f.flags) for f in frames})
    if network is None:
        if len(networks) > 1:
            raise InputError(
                f"the recording spans networks {', '.join(map(str, networks))}: "
                "give --network K (their system ids overlap)"
            )
        return frames
    if network not in networks:
        raise InputError(f"no traffic of network {network} in the recording")
    return [f for f in frames if network_of_flags(f.flags) == network]


def tlog(frames: Iterable[RawFrame]) -> bytes:
    """A telemetry log: per frame, its time (big-endian u64 microseconds since the Unix epoch),
    then its bytes."""
    return b"".join(_TLOG_TIME.pack(f.time_ns // 1000) + f.data for f in frames)


def write_tlog(frames: list[RawFrame], path: str | Path) -> int:
    try:
        Path(path).write_bytes(tlog(frames))
    except OSError as exc:
        raise InputError(f"cannot write {path}: {exc.strerror}") from None
    return len(frames)


def datagrams(frames: Iterable[RawFrame]) -> list[tuple[int, bytes]]:
    """(time_ns, datagram): the frames of one received datagram (consecutive, same time and
    peer) go together again; every sent frame is a datagram of its own."""
    out: list[tuple[int, bytes]] = []
    previous: RawFrame | None = None
    for frame in frames:
        joins = (
            previous is not None
            and not frame.tx
            and not previous.tx
            and (frame.time_ns, frame.peer) == (previous.time_ns, previous.peer)
        )
        if joins:
            out[-1] = (frame.time_ns, out[-1][1] + frame.data)
        else:
            out.append((frame.time_ns, frame.data))
        previous = frame
    return out


def schedule(packets: list[tuple[int, bytes]], speed: float) -> list[tuple[float, bytes]]:
    """(seconds after the first packet, packet), the recorded gaps divided by speed."""
    if not packets:
        return []
    first = packets[0][0]
    return [(max(0.0, (t - first) / 1e9 / speed), data) for t, data in packets]


def udp_socket(address: str) -> tuple[socket.socket, tuple]:
    """A UDP socket and the remote address of a udpout:HOST:PORT string."""
    try:
        endpoint = parse_endpoint(address)
        if endpoint.mode != "udpout":
            raise InputError(f"--udp needs udpout:HOST:PORT, got {address!r}")
        family, remote = resolve(endpoint)
    except LinkError as exc:
        raise InputError(str(exc)) from None
    return socket.socket(family, socket.SOCK_DGRAM), remote


def send(timed: list[tuple[float, bytes]], sock: socket.socket, remote: tuple) -> int:
    """Send each packet at its time after now; returns the number sent."""
    start = time.monotonic()
    try:
        for offset, data in timed:
            wait = start + offset - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            sock.sendto(data, remote)
    except OSError as exc:
        raise InputError(f"cannot send to {remote[0]}:{remote[1]}: {exc.strerror}") from None
    return len(timed)
