"""A link's sending side: messages packed under its system id (signed, if it signs), frames put
into datagrams of at most BATCH_BYTES for each address, and relays held back until `flush`."""

from collections.abc import Callable, Iterable, Sequence

from protocol.address import SockAddr
from protocol.mavlink import MAVLinkMessage, dialect
from protocol.signing import keep_fresh
from protocol.stats import Frame
from protocol.udp import FrameSocket

BATCH_BYTES = 1400
"""Frames sent together (a batch, or relays held back) leave in datagrams of at most this many
bytes, under an Ethernet MTU."""


class Outbox:
    """What a link sends, through sock; mav packs its frames (its sequence numbers and signing
    state), clock gives the Unix time (of signing timestamps, and of each send for the frame
    hook)."""

    def __init__(self, sock: FrameSocket, mav: dialect.MAVLink, clock: Callable[[], float]) -> None:
        self._sock = sock
        self._mav = mav
        self._clock = clock
        self._held: dict[SockAddr, list[Frame]] = {}
        """Relays held back for `flush`, by address."""

    def pack(self, msg: MAVLinkMessage) -> Frame:
        """msg as the link's next frame."""
        keep_fresh(self._mav, self._clock())
        raw = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return raw, msg

    def send(self, frames: Sequence[Frame], addresses: Iterable[SockAddr]) -> None:
        """Frames in order to each address, as few datagrams as they fit, after the relays held
        back (a tick must not overtake them)."""
        if self._held:
            self.flush()
        now = self._clock()
        for addr in addresses:
            self._send_packed(frames, addr, now)

    def hold(self, frame: Frame, addresses: Iterable[SockAddr]) -> None:
        """Keep a relay for these addresses until `flush` (or the next send)."""
        for addr in addresses:
            self._held.setdefault(addr, []).append(frame)

    def flush(self) -> None:
        """Send the relays held back, each address's frames in order."""
        held, self._held = self._held, {}
        now = self._clock()
        for addr, frames in held.items():
            self._send_packed(frames, addr, now)

    def _send_packed(self, frames: Sequence[Frame], addr: SockAddr, now: float) -> None:
        """Frames in order to one address, BATCH_BYTES at most a datagram, sent at now."""
        batch: list[Frame] = []
        size = 0
        for frame in frames:
            if batch and size + len(frame[0]) > BATCH_BYTES:
                self._sock.sendto(batch, addr, now)
                batch, size = [], 0
            batch.append(frame)
            size += len(frame[0])
        self._sock.sendto(batch, addr, now)
