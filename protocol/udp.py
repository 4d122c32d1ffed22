"""A link's UDP socket: non-blocking, bound as its endpoint says, sized for what queues while the
link's owner is busy; datagrams of whole frames out (each counted when it leaves), raw datagrams
in. `open_socket` wraps it in the impairment when the link has one
(`protocol.impaired_socket`)."""

import errno
import ipaddress
import logging
import math
import select
import socket
import time
from collections.abc import Sequence
from typing import Protocol

from protocol.address import Endpoint, SockAddr, resolve
from protocol.errors import AddressInUseError, LinkError
from protocol.impair import Impairment
from protocol.impaired_socket import ImpairedSocket
from protocol.stats import Frame, Tally

logger = logging.getLogger(__name__)

MAX_DATAGRAM_BYTES = 65535
RECV_BUFFER_BYTES = 1 << 20
"""SO_RCVBUF asked for by default; Linux doubles it (for its bookkeeping), up to twice
net.core.rmem_max, and keeps what it grants whatever is asked later."""
DATAGRAM_COST_BYTES = 832
"""What one datagram of a MAVLink frame takes of a Linux socket's receive buffer (its truesize on
loopback, measured: a 2 MiB buffer holds 2520 of them)."""
RECEIVE_HOLD_S = 2.0
"""A hub's buffer is sized to hold this long of its peers' frames while it is busy elsewhere."""


class FrameSocket(Protocol):
    """What a link sends and receives through: `UdpSocket`, or an `ImpairedSocket` around one."""

    @property
    def in_flight(self) -> int:
        """Datagrams held back, both ways."""
        ...

    def sendto(self, frames: Sequence[Frame], addr: SockAddr, now: float) -> None:
        """Frames to addr, in one datagram (impaired: each in its own, as its fate says), shown
        to the frame hook as sent at now (Unix time)."""
        ...

    def recvfrom(self) -> tuple[bytes, SockAddr]:
        """The next datagram and its sender; BlockingIOError when none is queued."""
        ...

    def wait(self, deadline: float | None) -> None:
        """Wait until there may be a datagram to read, or until deadline (time.monotonic)."""
        ...

    def fileno(self) -> int: ...

    def getsockname(self) -> SockAddr: ...

    def getsockopt(self, level: int, option: int) -> int: ...

    def close(self) -> None: ...


class UdpSocket:
    """A non-blocking UDP socket that sends each datagram at once and tells tally."""

    in_flight = 0

    def __init__(self, sock: socket.socket, tally: Tally) -> None:
        self._sock = sock
        self._tally = tally

    def sendto(self, frames: Sequence[Frame], addr: SockAddr, now: float) -> None:
        """Send frames in one datagram; a failure is counted, not raised."""
        try:
            self._sock.sendto(b"".join(raw for raw, _ in frames), addr)
        except OSError as exc:
            self._tally.send_failed()
            logger.debug("send of %d frame(s) to %s failed: %s", len(frames), addr, exc)
            return
        self._tally.sent(frames, addr, now)

    def recvfrom(self) -> tuple[bytes, SockAddr]:
        return self._sock.recvfrom(MAX_DATAGRAM_BYTES)

    def wait(self, deadline: float | None) -> None:
        timeout = None if deadline is None else max(deadline - time.monotonic(), 0.0)
        select.select([self._sock], [], [], timeout)

    def fileno(self) -> int:
        return self._sock.fileno()

    def getsockname(self) -> SockAddr:
        return self._sock.getsockname()

    def getsockopt(self, level: int, option: int) -> int:
        return self._sock.getsockopt(level, option)

    def close(self) -> None:
        self._sock.close()


def open_socket(
    endpoint: Endpoint,
    tally: Tally,
    *,
    receive_buffer: int = RECV_BUFFER_BYTES,
    impairment: Impairment | None = None,
    system: int = 0,
) -> tuple[FrameSocket, SockAddr | None]:
    """The socket of a link at endpoint, and the remote a udpout link sends to (None: udpin);
    with an impairment, wrapped in it (its random streams keyed by system, the link's swarm-wide
    id). LinkError (AddressInUseError) if it cannot be opened."""
    family, sockaddr = resolve(endpoint)
    remote: SockAddr | None = None
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
        if endpoint.mode == "udpin":
            sock.bind(sockaddr)
        else:
            remote = sockaddr
            sock.bind((_local_host_for(family, sockaddr[0]), 0))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise AddressInUseError(f"cannot open {endpoint}: address already in use") from exc
        raise LinkError(f"cannot open {endpoint}: {exc.strerror}") from exc
    plain = UdpSocket(sock, tally)
    if impairment is None:
        return plain, remote
    return ImpairedSocket(plain, impairment, system, tally), remote


def receive_buffer_for(datagrams_per_s: float, hold_s: float = RECEIVE_HOLD_S) -> int:
    """The SO_RCVBUF to ask for so that a socket holds hold_s seconds of datagrams arriving at
    this rate (never less than RECV_BUFFER_BYTES; Linux grants at most twice
    net.core.rmem_max)."""
    datagrams = datagrams_per_s * hold_s
    return max(RECV_BUFFER_BYTES, math.ceil(datagrams * DATAGRAM_COST_BYTES / 2))


def _local_host_for(family: socket.AddressFamily, remote_host: str) -> str:
    """Bind a client to loopback when its remote is on loopback, else to every interface."""
    loopback = ipaddress.ip_address(remote_host.partition("%")[0]).is_loopback
    if family == socket.AF_INET6:
        return "::1" if loopback else "::"
    return "127.0.0.1" if loopback else "0.0.0.0"
