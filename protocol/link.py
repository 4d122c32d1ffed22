"""MAVLink 2 over UDP on a raw non-blocking socket: one peer (udpout) or a hub of many (udpin).

Unlike pymavlink's ``udpin``, which answers only the last peer it heard, a Link keeps one address
per system id, learned from the frames it accepts, so a GCS can talk to every vehicle.
Each datagram holds whole frames: a frame cut off at the end of a datagram is counted as
truncated and dropped, and never joins with the next datagram from that peer. An impaired link
(protocol/impair.py) loses and delays datagrams both ways, as a bad radio would.
"""

import errno
import ipaddress
import logging
import math
import select
import socket
import time
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Literal

from protocol.address import Endpoint, SockAddr, parse_endpoint, resolve
from protocol.errors import AddressInUseError, LinkError, UnknownSystemError
from protocol.impair import Channel, Impairment, Way
from protocol.mavlink import MAVLinkMessage, dialect, vehicle_id
from protocol.signing import KEY_BYTES, Parser, keep_fresh, sign_outgoing

logger = logging.getLogger(__name__)

Direction = Literal["rx", "tx"]
FrameHook = Callable[[Direction, float, SockAddr, bytes, MAVLinkMessage | None], None]
"""on_frame(direction, time_s, peer, raw_bytes, msg): msg is None for a frame the link dropped
(received and refused, or lost to the impairment either way)."""

MAX_DATAGRAM_BYTES = 65535
MAX_DATAGRAMS_PER_POLL = 4096
RECV_BUFFER_BYTES = 1 << 20
"""SO_RCVBUF asked for by default; Linux doubles it (for its bookkeeping), up to twice
net.core.rmem_max, and keeps what it grants whatever is asked later."""
DATAGRAM_COST_BYTES = 832
"""What one datagram of a MAVLink frame takes of a Linux socket's receive buffer (its truesize on
loopback, measured: a 2 MiB buffer holds 2520 of them)."""
BATCH_BYTES = 1400
"""Relays held back (`Link.forward(hold=True)`) leave in datagrams of at most this many bytes,
under an Ethernet MTU."""
RECEIVE_HOLD_S = 2.0
"""A hub's buffer is sized to hold this long of its peers' frames while it is busy elsewhere."""

_MARKER_V1 = 0xFE
_MARKER_V2 = 0xFD
_BAD_DATA_REASONS = (("Bad prefix", "bad_prefix"), ("CRC", "bad_crc"), ("incompat", "bad_flags"))


_Held = tuple[bytes, SockAddr, MAVLinkMessage | None]
"""A datagram the impairment holds: its bytes, its peer, and the message of one to send."""


@dataclass
class LinkStats:
    """Counters of one link; every received frame lands in exactly one of the rx-side counters."""

    rx: Counter[str] = field(default_factory=Counter)
    """Accepted frames by message type."""
    tx: Counter[str] = field(default_factory=Counter)
    """Frames sent by message type (a broadcast counts once per destination; relays held back
    share datagrams)."""
    rx_datagrams: int = 0
    tx_datagrams: int = 0
    rx_bytes: int = 0
    tx_bytes: int = 0
    malformed: Counter[str] = field(default_factory=Counter)
    """Dropped frames by reason: bad_prefix, bad_crc, bad_flags, truncated, mavlink1, bad_frame."""
    unknown_msgid: Counter[int] = field(default_factory=Counter)
    """Dropped frames of message ids the dialect lacks, by id."""
    unsigned: int = 0
    """Frames without a signature, dropped because signing is on."""
    bad_signature: int = 0
    """Signed frames whose HMAC does not match our key."""
    replayed: int = 0
    """Correctly signed frames with a stale timestamp (a replay, or a stream far behind)."""
    unknown_system: Counter[int] = field(default_factory=Counter)
    """Frames from system ids outside allowed_systems, by id."""
    send_errors: int = 0
    address_changes: int = 0
    """Times a known system id was heard from a new address (and the new one kept)."""
    impaired: Counter[str] = field(default_factory=Counter)
    """Datagrams the impairment lost or held: dropped_out, dropped_in, delayed_out, delayed_in
    (a datagram lost on the way in never reaches the other counters)."""

    def __add__(self, other: "LinkStats") -> "LinkStats":
        """The counters of two links together."""
        return LinkStats(
            **{f.name: getattr(self, f.name) + getattr(other, f.name) for f in fields(self)}
        )

    @property
    def rx_dropped(self) -> int:
        """All received frames the link dropped."""
        return (
            self.malformed.total()
            + self.unknown_msgid.total()
            + self.unsigned
            + self.bad_signature
            + self.replayed
            + self.unknown_system.total()
        )

    def summary(self) -> dict:
        """The counters as JSON-ready data: totals, and every drop reason that occurred."""
        dropped = {f"malformed_{k}": v for k, v in self.malformed.items()}
        dropped |= {
            "unknown_msgid": self.unknown_msgid.total(),
            "unsigned": self.unsigned,
            "bad_signature": self.bad_signature,
            "replayed": self.replayed,
            "unknown_system": self.unknown_system.total(),
        }
        return {
            "rx_frames": self.rx.total(),
            "tx_frames": self.tx.total(),
            "tx_datagrams": self.tx_datagrams,
            "rx_by_type": dict(self.rx),
            "rx_dropped": self.rx_dropped,
            "dropped": {k: v for k, v in dropped.items() if v},
            "send_errors": self.send_errors,
        } | ({"impaired": dict(self.impaired)} if self.impaired else {})


@dataclass
class Peer:
    """What the link knows of one remote system."""

    address: SockAddr
    last_heard_s: float


@dataclass(frozen=True, slots=True)
class Received:
    """An accepted frame: the decoded message, the address it came from, the time it arrived,
    and the network (the link's `network`) it came in on."""

    msg: MAVLinkMessage
    peer: SockAddr
    time_s: float
    network: int = 0


class Link:
    """A UDP MAVLink 2 link; ``udpin:HOST:PORT`` listens (hub), ``udpout:HOST:PORT`` sends to one.

    With ``signing_key`` every outgoing frame is signed and every incoming frame must carry a
    valid signature with a fresh timestamp. ``allowed_systems``, if given, drops frames from
    other system ids. ``on_frame`` sees the exact bytes of every frame received (accepted or
    not) and sent. ``clock`` gives Unix time in seconds, for frame times and signing timestamps.
    ``impairment`` loses and delays datagrams both ways; delays are in real (monotonic) seconds,
    so a caller must call poll() or send() often for held datagrams to leave on time.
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
        self.on_frame = on_frame
        self.stats = LinkStats()
        self._clock = clock
        self.impairment = impairment
        self._out: Channel[_Held] | None = None
        self._in: Channel[_Held] | None = None
        if impairment is not None:
            system = vehicle_id(network, source_system)  # one stream per link of a station
            self._out = Channel(impairment, system, "out")
            self._in = Channel(impairment, system, "in")
        self._allowed = None if allowed_systems is None else frozenset(allowed_systems)
        self._peers: dict[int, Peer] = {}
        self._relays: dict[SockAddr, list[tuple[bytes, MAVLinkMessage]]] = {}
        """Relays held back for `flush`, by address."""
        self._parsers: dict[SockAddr, Parser] = {}
        self._mav = dialect.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._signing = self._mav.signing
        if signing_key is not None:
            sign_outgoing(self._mav, signing_key, link_id, clock())
        family, sockaddr = resolve(self.endpoint)
        self._remote: SockAddr | None = None
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            self._sock.setblocking(False)
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, receive_buffer)
            if self.endpoint.mode == "udpin":
                self._sock.bind(sockaddr)
            else:
                self._remote = sockaddr
                self._sock.bind((_local_host_for(family, sockaddr[0]), 0))
        except OSError as exc:
            self._sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise AddressInUseError(
                    f"cannot open {self.endpoint}: address already in use"
                ) from exc
            raise LinkError(f"cannot open {self.endpoint}: {exc.strerror}") from exc

    # -- properties -------------------------------------------------------------------------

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
        return MappingProxyType(self._peers)

    @property
    def signing_key(self) -> bytes | None:
        """The key it signs and checks frames with (None: no signing)."""
        return self._signing.secret_key

    @property
    def in_flight(self) -> int:
        """Datagrams the impairment holds back, both ways (0 on an unimpaired link)."""
        return 0 if self._in is None else len(self._in) + len(self._out)

    def address_of(self, sysid: int) -> SockAddr:
        """The address frames from sysid last came from."""
        peer = self._peers.get(sysid)
        if peer is None:
            raise UnknownSystemError(
                f"no frame received yet from system {sysid} on {self.endpoint}"
            )
        return peer.address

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
        """Wait up to timeout seconds (None: forever) for data, then read every queued datagram."""
        if self._in is not None:
            return self._poll_impaired(timeout)
        if timeout != 0.0:
            readable, _, _ = select.select([self._sock], [], [], timeout)
            if not readable:
                return []
        received: list[Received] = []
        self._read(self._on_datagram, received)
        return received

    def _read(self, accept: Callable[..., None], received: list[Received]) -> None:
        """Pass every datagram queued on the socket (at most MAX_DATAGRAMS_PER_POLL) to accept."""
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, peer = self._sock.recvfrom(MAX_DATAGRAM_BYTES)
            except BlockingIOError:
                break
            accept(data, peer, self._clock(), received)

    def _on_datagram(self, data: bytes, peer: SockAddr, now: float, out: list[Received]) -> None:
        self.stats.rx_datagrams += 1
        self.stats.rx_bytes += len(data)
        parser = self._parsers.get(peer)
        if parser is None:
            parser = self._parsers[peer] = self._new_parser()
        chunk, consumed, reason = data, 0, "truncated"
        while True:
            try:
                m = parser.parse_char(chunk)
            except Exception as exc:  # untrusted bytes must never escape as an exception
                logger.debug("parser error from %s: %s", peer, exc)
                reason = "bad_frame"
                break
            if m is None:
                break
            consumed += len(m.get_msgbuf())
            self._on_frame_in(m, parser, peer, now, out)
            chunk = b""
        if consumed < len(data):  # a partial frame is left: drop it and start the peer afresh
            self._drop(now, peer, data[consumed:], reason)
            self._parsers[peer] = self._new_parser()

    def _new_parser(self) -> Parser:
        parser = Parser(None, srcSystem=self._mav.srcSystem, srcComponent=self._mav.srcComponent)
        parser.robust_parsing = True
        parser.signing = self._signing  # one replay state and timestamp for the whole link
        return parser

    def _on_frame_in(
        self, m: MAVLinkMessage, parser: Parser, peer: SockAddr, now: float, out: list[Received]
    ) -> None:
        raw = bytes(m.get_msgbuf())
        if isinstance(m, dialect.MAVLink_bad_data):
            if m.reason == "Invalid signature":
                if not (raw[0] == _MARKER_V2 and raw[2] & dialect.MAVLINK_IFLAG_SIGNED):
                    self.stats.unsigned += 1
                elif parser.signature_fault == "replayed":
                    self.stats.replayed += 1
                else:
                    self.stats.bad_signature += 1
                self._notify("rx", now, peer, raw, None)
            else:
                self._drop(now, peer, raw, _classify(m.reason))
            return
        if isinstance(m, dialect.MAVLink_unknown):
            self.stats.unknown_msgid[_frame_msgid(raw)] += 1
            self._notify("rx", now, peer, raw, None)
            return
        if raw[0] == _MARKER_V1:
            self._drop(now, peer, raw, "mavlink1")
            return
        sysid = m.get_srcSystem()
        if self._allowed is not None and sysid not in self._allowed:
            self.stats.unknown_system[sysid] += 1
            self._notify("rx", now, peer, raw, None)
            return
        self._learn(sysid, peer, now)
        self.stats.rx[m.get_type()] += 1
        self._notify("rx", now, peer, raw, m)
        out.append(Received(m, peer, now, self.network))

    def _learn(self, sysid: int, peer: SockAddr, now: float) -> None:
        known = self._peers.get(sysid)
        if known is None:
            self._peers[sysid] = Peer(peer, now)
            return
        if known.address != peer:
            self.stats.address_changes += 1
            known.address = peer
        known.last_heard_s = now

    def _drop(self, now: float, peer: SockAddr, raw: bytes, reason: str) -> None:
        self.stats.malformed[reason] += 1
        self._notify("rx", now, peer, raw, None)

    def _notify(
        self, direction: Direction, now: float, peer: SockAddr, raw: bytes, m: MAVLinkMessage | None
    ) -> None:
        if self.on_frame is not None:
            self.on_frame(direction, now, peer, raw, m)

    # -- sending ----------------------------------------------------------------------------

    def send(
        self, msg: MAVLinkMessage, *, sysid: int | None = None, addr: SockAddr | None = None
    ) -> bytes:
        """Pack msg under our system id and send it to addr, else to sysid's address, else to
        the udpout remote; returns the frame's bytes."""
        if addr is None:
            if sysid is not None:
                addr = self.address_of(sysid)
            elif self._remote is not None:
                addr = self._remote
            else:
                raise LinkError(f"{self.endpoint} listens: say which sysid or addr to send to")
        raw = self._pack(msg)
        self._transmit(raw, msg, [addr])
        return raw

    def broadcast(self, msg: MAVLinkMessage, *, exclude: Collection[int] = ()) -> bytes:
        """Pack msg once and send it to every known system not in exclude, one datagram per
        distinct address (udpout: to the remote); returns the frame's bytes."""
        raw = self._pack(msg)
        self._transmit(raw, msg, self._broadcast_addresses(exclude))
        return raw

    def _broadcast_addresses(self, exclude: Collection[int] = ()) -> list[SockAddr]:
        """Where a broadcast goes: the udpout remote, else every known system not in exclude."""
        if self._remote is not None:
            return [self._remote]
        return self._addresses(s for s in self._peers if s not in exclude)

    def forward(
        self,
        msg: MAVLinkMessage,
        *,
        sysids: Iterable[int] | None = None,
        exclude: Collection[int] = (),
        foreign: bool = False,
        hold: bool = False,
    ) -> int:
        """Relay a received frame's exact bytes (its source system id and signature kept) to
        sysids (default: every known system), never to its source system (unless the frame is
        foreign: it came in on another link, from another network) or to exclude; returns the
        number of copies. Systems behind one router share an address: the router gets one copy,
        even if the source is behind it too (a vehicle ignores its own frames). With hold (on an
        unimpaired link) the copies wait for `flush`, which packs each address's into as few
        datagrams as they fit: a loaded station then makes one system call per receiver, not
        per frame and receiver."""
        origin = None if foreign else msg.get_srcSystem()
        targets = self._peers if sysids is None else sysids
        addresses = self._addresses(s for s in targets if s != origin and s not in exclude)
        raw = bytes(msg.get_msgbuf())
        if hold and self._out is None:
            for addr in addresses:
                self._relays.setdefault(addr, []).append((raw, msg))
        else:
            self._transmit(raw, msg, addresses)
        return len(addresses)

    def flush(self) -> None:
        """Send the relays held back, each address's frames in order."""
        relays, self._relays = self._relays, {}
        now = self._clock()
        for addr, frames in relays.items():
            self._send_packed(frames, addr, now)

    def broadcast_together(self, messages: Sequence[MAVLinkMessage]) -> None:
        """As `broadcast` for each message, but packed into as few datagrams as they fit, as
        PX4 sends what one turn of its loop has to send (on an impaired link: one by one)."""
        if self._out is not None or not messages:
            for msg in messages:
                self.broadcast(msg)
            return
        if self._relays:
            self.flush()
        frames = [(self._pack(msg), msg) for msg in messages]
        now = self._clock()
        for addr in self._broadcast_addresses():
            self._send_packed(frames, addr, now)

    def _send_packed(
        self, frames: list[tuple[bytes, MAVLinkMessage]], addr: SockAddr, now: float
    ) -> None:
        """Frames in order to one address, BATCH_BYTES at most a datagram."""
        batch: list[tuple[bytes, MAVLinkMessage]] = []
        size = 0
        for raw, msg in frames:
            if batch and size + len(raw) > BATCH_BYTES:
                self._sendto_batch(batch, addr, now)
                batch, size = [], 0
            batch.append((raw, msg))
            size += len(raw)
        self._sendto_batch(batch, addr, now)

    def _addresses(self, sysids: Iterable[int]) -> list[SockAddr]:
        """Distinct addresses of sysids, in first-seen order."""
        return list(dict.fromkeys(self.address_of(s) for s in sysids))

    def _pack(self, msg: MAVLinkMessage) -> bytes:
        keep_fresh(self._mav, self._clock())
        raw = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return raw

    def _transmit(self, raw: bytes, msg: MAVLinkMessage, addresses: Iterable[SockAddr]) -> None:
        if self._relays:  # relays held back go first: a tick must not overtake them
            self.flush()
        now = self._clock()
        if self._out is not None:
            self._send_due()
        for addr in addresses:
            if self._out is None or not self._impair(self._out, "out", now, addr, raw, msg):
                self._sendto(raw, msg, addr, now)

    def _sendto(self, raw: bytes, msg: MAVLinkMessage, addr: SockAddr, now: float) -> None:
        self._sendto_batch([(raw, msg)], addr, now)

    def _sendto_batch(
        self, frames: list[tuple[bytes, MAVLinkMessage]], addr: SockAddr, now: float
    ) -> None:
        """Send frames in one datagram; each is counted and seen by on_frame."""
        try:
            self._sock.sendto(b"".join(raw for raw, _ in frames), addr)
        except OSError as exc:
            self.stats.send_errors += 1
            logger.debug("send of %d frame(s) to %s failed: %s", len(frames), addr, exc)
            return
        self.stats.tx_datagrams += 1
        for raw, msg in frames:
            self.stats.tx[msg.get_type()] += 1
            self.stats.tx_bytes += len(raw)
            self._notify("tx", now, addr, raw, msg)

    # -- impairment -------------------------------------------------------------------------

    def _poll_impaired(self, timeout: float | None) -> list[Received]:
        """poll() through the impairment: the wait also ends when a held datagram is due (to
        send it or deliver it) and goes on until a frame is delivered or timeout has passed."""
        deadline = None if timeout is None else time.monotonic() + timeout
        received: list[Received] = []
        while True:
            self._send_due()
            self._read(self._on_impaired_datagram, received)
            for data, peer, _ in self._in.due(time.monotonic()):
                self._on_datagram(data, peer, self._clock(), received)
            now = time.monotonic()
            if received or (deadline is not None and now >= deadline):
                return received
            dues = [t for t in (deadline, self._out.next_due, self._in.next_due) if t is not None]
            select.select([self._sock], [], [], max(min(dues) - now, 0.0) if dues else None)

    def _on_impaired_datagram(
        self, data: bytes, peer: SockAddr, now: float, out: list[Received]
    ) -> None:
        if not self._impair(self._in, "in", now, peer, data):
            self._on_datagram(data, peer, now, out)

    def _impair(
        self,
        channel: Channel[_Held],
        way: Way,
        now: float,
        peer: SockAddr,
        raw: bytes,
        msg: MAVLinkMessage | None = None,
    ) -> bool:
        """Whether the impairment takes a datagram: loses it (on_frame sees it with msg None) or
        holds it until due; else it goes on at once."""
        delay = channel.fate()
        if delay is None:
            self.stats.impaired[f"dropped_{way}"] += 1
            self._notify("tx" if way == "out" else "rx", now, peer, raw, None)
        elif delay > 0.0:
            self.stats.impaired[f"delayed_{way}"] += 1
            channel.hold(time.monotonic() + delay, (raw, peer, msg))
        return delay != 0.0

    def _send_due(self) -> None:
        for raw, addr, msg in self._out.due(time.monotonic()):
            self._sendto(raw, msg, addr, self._clock())


def receive_buffer_for(datagrams_per_s: float, hold_s: float = RECEIVE_HOLD_S) -> int:
    """The SO_RCVBUF to ask for so that a socket holds hold_s seconds of datagrams arriving at
    this rate (never less than RECV_BUFFER_BYTES; Linux grants at most twice
    net.core.rmem_max)."""
    datagrams = datagrams_per_s * hold_s
    return max(RECV_BUFFER_BYTES, math.ceil(datagrams * DATAGRAM_COST_BYTES / 2))


def _classify(reason: str) -> str:
    """Short counter key for a pymavlink bad-data reason."""
    return next((key for needle, key in _BAD_DATA_REASONS if needle in reason), "bad_frame")


def _frame_msgid(raw: bytes) -> int:
    """Message id from a frame's header (MAVLink_unknown only keeps it in its type name)."""
    return int.from_bytes(raw[7:10], "little") if raw[0] == _MARKER_V2 else raw[5]


def _local_host_for(family: socket.AddressFamily, remote_host: str) -> str:
    """Bind a client to loopback when its remote is on loopback, else to every interface."""
    loopback = ipaddress.ip_address(remote_host.partition("%")[0]).is_loopback
    if family == socket.AF_INET6:
        return "::1" if loopback else "::"
    return "127.0.0.1" if loopback else "0.0.0.0"
