"""MAVLink 2 over UDP on a raw non-blocking socket: one peer (udpout) or a hub of many (udpin).

Unlike pymavlink's ``udpin``, which answers only the last peer it heard, a Link keeps one address
per system id, learned from the frames it accepts, so a GCS can talk to every vehicle. It is made
of parts with one job each: the socket (`protocol.udp`), as a bad radio when impaired
(`protocol.impaired_socket`), the address book (`protocol.peers`), the receiving side
(`protocol.receiving`), the sending side (`protocol.sending`) and the counters
(`protocol.stats`).

A message goes out with `send(msg, to=...)`, a batch sharing datagrams with
`send_batch(messages, to=...)`; a received frame is relayed as it is with `forward`.
"""

import socket
import threading
import time
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from types import MappingProxyType

from protocol.address import Endpoint, SockAddr, parse_endpoint
from protocol.errors import LinkError
from protocol.impair import Impairment
from protocol.mavlink import MAVLinkMessage, dialect, vehicle_id
from protocol.peers import EVERYONE, AddressBook, Everyone, Peer, Recipient
from protocol.receiving import Received, Receiver
from protocol.sending import BATCH_BYTES, Outbox
from protocol.signing import KEY_BYTES, sign_outgoing
from protocol.stats import Direction, FrameHook, LinkStats, Tally
from protocol.udp import DATAGRAM_COST_BYTES, RECV_BUFFER_BYTES, open_socket, receive_buffer_for

__all__ = [
    "BATCH_BYTES",
    "DATAGRAM_COST_BYTES",
    "EVERYONE",
    "RECV_BUFFER_BYTES",
    "Direction",
    "Everyone",
    "FrameHook",
    "Link",
    "LinkStats",
    "Peer",
    "Received",
    "Recipient",
    "receive_buffer_for",
]

MAX_DATAGRAMS_PER_POLL = 4096


class Link:
    """A UDP MAVLink 2 link; ``udpin:HOST:PORT`` listens (hub), ``udpout:HOST:PORT`` sends to one.

    With ``signing_key`` every outgoing frame is signed and every incoming frame must carry a
    valid signature with a fresh timestamp. ``allowed_systems``, if given, drops frames from
    other system ids. ``on_frame`` sees the exact bytes of every frame received (accepted or
    not) and sent. ``clock`` gives Unix time in seconds, for frame times and signing timestamps.
    ``impairment`` loses and delays datagrams both ways, each frame in a datagram of its own
    (`protocol.impaired_socket`); delays are in real (monotonic) seconds, so a caller must call
    poll() or send() often for held datagrams to leave on time.
    A thread may send while another receives or sends (a station's heartbeat keeps its period
    while its loop is busy); one thread receives. The frame hook is then called from both
    (`protocol.networks.Networks.set_frame_hook` calls its hook one frame at a time).
    ``receive_buffer`` is the SO_RCVBUF asked for (`receive_buffer_for`), what queues while the
    caller is busy; ``receive_buffer_bytes`` is what the kernel granted. ``network`` tags what it
    receives, for a station that serves several (`protocol.networks`).
    """

    def __init__(
        self,
        address: str | Endpoint,
        *,
        source_system: int,
        source_component: int,
        signing_key: bytes | None = None,
        link_id: int = 0,
        allowed_systems: Collection[int] | None = None,
        on_frame: FrameHook | None = None,
        clock: Callable[[], float] = time.time,
        impairment: Impairment | None = None,
        receive_buffer: int = RECV_BUFFER_BYTES,
        network: int = 0,
    ) -> None:
        self.network = network
        self.endpoint = address if isinstance(address, Endpoint) else parse_endpoint(address)
        if signing_key is not None and len(signing_key) != KEY_BYTES:
            raise LinkError(f"signing key must be {KEY_BYTES} bytes, got {len(signing_key)}")
        self.impairment = impairment
        self._clock = clock
        self._tally = Tally(clock, on_frame)
        self.stats = self._tally.stats
        self._mav = dialect.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        if signing_key is not None:
            sign_outgoing(self._mav, signing_key, link_id, clock())
        self._sock, remote = open_socket(
            self.endpoint,
            self._tally,
            receive_buffer=receive_buffer,
            impairment=impairment,
            system=vehicle_id(network, source_system),  # one stream per link of a station
        )
        self._book = AddressBook(self.endpoint, remote, self.stats)
        self._receiver = Receiver(self._mav, self._tally, self._book, allowed_systems, network)
        self._outbox = Outbox(self._sock, self._mav, clock)
        self._lock = threading.RLock()
        """Held by every send (sequence numbers, signing state, relays held back) and socket
        read, not while a datagram is parsed: a sending thread waits at most one send or
        read."""

    # -- what it is and knows ---------------------------------------------------------------

    @property
    def on_frame(self) -> FrameHook | None:
        return self._tally.on_frame

    @on_frame.setter
    def on_frame(self, hook: FrameHook | None) -> None:
        self._tally.on_frame = hook

    @property
    def local_address(self) -> SockAddr:
        """The bound local socket address (its port is the real one when 0 was asked)."""
        return self._sock.getsockname()

    @property
    def receive_buffer_bytes(self) -> int:
        """The receive buffer the kernel granted (SO_RCVBUF read back)."""
        return self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)

    @property
    def port(self) -> int:
        """The bound local port."""
        return self.local_address[1]

    @property
    def source_system(self) -> int:
        return self._mav.srcSystem

    @property
    def peers(self) -> Mapping[int, Peer]:
        """Known systems by id, each with its latest address and when it was last heard."""
        return MappingProxyType(self._book.peers)

    @property
    def signing_key(self) -> bytes | None:
        """The key it signs and checks frames with (None: no signing)."""
        return self._mav.signing.secret_key

    @property
    def in_flight(self) -> int:
        """Datagrams the impairment holds back, both ways (0 on an unimpaired link)."""
        return self._sock.in_flight

    def address_of(self, sysid: int) -> SockAddr:
        """The address frames from sysid last came from."""
        return self._book.address_of(sysid)

    def fileno(self) -> int:
        """The socket's descriptor, for callers that select on several sources."""
        return self._sock.fileno()

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> "Link":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- receiving --------------------------------------------------------------------------

    def poll(self, timeout: float | None = 0.0) -> list[Received]:
        """Read every queued datagram; while none of their frames is accepted, wait for more up
        to timeout seconds (None: forever). An impaired link's held datagrams leave and arrive
        meanwhile, on time."""
        deadline = None if timeout is None else time.monotonic() + timeout
        received: list[Received] = []
        while True:
            self._read(received)
            if received or (deadline is not None and time.monotonic() >= deadline):
                return received
            self._sock.wait(deadline)

    def _read(self, received: list[Received]) -> None:
        """Take every datagram queued on the socket (at most MAX_DATAGRAMS_PER_POLL)."""
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            with self._lock:  # an impaired socket sends what is due as it reads
                try:
                    data, peer = self._sock.recvfrom()
                except BlockingIOError:
                    break
            self._receiver.datagram(data, peer, self._clock(), received)

    # -- sending ----------------------------------------------------------------------------

    def send(self, msg: MAVLinkMessage, *, to: Recipient = None) -> bytes:
        """Pack msg under our system id and send it to a system, an address or everyone known
        (`Recipient`; by default the udpout remote), one datagram per distinct address; returns
        the frame's bytes. Send failures are counted (`stats.send_errors`), not raised."""
        with self._lock:
            addresses = self._book.resolve(to)
            frame = self._outbox.pack(msg)
            self._outbox.send([frame], addresses)
        return frame[0]

    def send_batch(self, messages: Sequence[MAVLinkMessage], *, to: Recipient = None) -> None:
        """As `send` for each message, but packed into as few datagrams as they fit, as PX4
        sends what one turn of its loop has to send."""
        if messages:
            with self._lock:
                addresses = self._book.resolve(to)
                self._outbox.send([self._outbox.pack(msg) for msg in messages], addresses)

    def forward(
        self,
        msg: MAVLinkMessage,
        *,
        to: Iterable[int] | Everyone = EVERYONE,
        foreign: bool = False,
        hold: bool = False,
    ) -> int:
        """Relay a received frame's exact bytes (its source system id and signature kept) to
        these systems (default: every known system), never to its source system (unless the
        frame is foreign: it came in on another link, from another network); returns the
        number of copies. Systems behind one router share an address: the router gets one copy,
        even if the source is behind it too (a vehicle ignores its own frames). With hold the
        copies wait for `flush` (or the next send), which packs each address's into as few
        datagrams as they fit: a loaded station then makes one system call per receiver, not
        per frame and receiver."""
        origin = None if foreign else msg.get_srcSystem()
        frame = (bytes(msg.get_msgbuf()), msg)
        with self._lock:
            addresses = self._book.addresses(s for s in self._book.systems(to) if s != origin)
            if hold:
                self._outbox.hold(frame, addresses)
            else:
                self._outbox.send([frame], addresses)
        return len(addresses)

    def flush(self) -> None:
        """Send the relays held back, each address's frames in order."""
        with self._lock:
            self._outbox.flush()
