"""A link's counters (`LinkStats`) and its tally: what every part of the link reports to, which
counts each frame and datagram and shows each frame to the link's frame hook."""

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields
from typing import Literal

from protocol.address import SockAddr
from protocol.impair import Way
from protocol.mavlink import MAVLinkMessage

Direction = Literal["rx", "tx"]
FrameHook = Callable[[Direction, float, SockAddr, bytes, MAVLinkMessage | None], None]
"""on_frame(direction, time_s, peer, raw_bytes, msg): msg is None for a frame the link dropped
(received and refused, or lost to the impairment either way)."""
Frame = tuple[bytes, MAVLinkMessage]
"""A frame to send: its bytes and the message they pack."""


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
    """Dropped frames by reason: bad_prefix, bad_crc, bad_flags, truncated, bad_frame."""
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


class Tally:
    """A link's counters and frame hook; ``clock`` gives the Unix time of what happens by
    itself (a held datagram leaving or arriving)."""

    def __init__(self, clock: Callable[[], float], on_frame: FrameHook | None = None) -> None:
        self.stats = LinkStats()
        self.on_frame = on_frame
        self.clock = clock

    def show(
        self, direction: Direction, now: float, peer: SockAddr, raw: bytes, m: MAVLinkMessage | None
    ) -> None:
        """Let the frame hook see one frame."""
        if self.on_frame is not None:
            self.on_frame(direction, now, peer, raw, m)

    def sent(self, frames: Sequence[Frame], addr: SockAddr, now: float) -> None:
        """A datagram of these frames left for addr: each frame is counted, and shown as sent at
        now (the copies of one send to several addresses at the same time)."""
        self.stats.tx_datagrams += 1
        for raw, msg in frames:
            self.stats.tx[msg.get_type()] += 1
            self.stats.tx_bytes += len(raw)
            self.show("tx", now, addr, raw, msg)

    def send_failed(self) -> None:
        self.stats.send_errors += 1

    def lost(self, way: Way, raw: bytes, peer: SockAddr, now: float) -> None:
        """The impairment lost a datagram on its way out or in: counted, and shown dropped."""
        self.stats.impaired[f"dropped_{way}"] += 1
        self.show("tx" if way == "out" else "rx", now, peer, raw, None)

    def held(self, way: Way) -> None:
        """The impairment holds a datagram back on its way out or in."""
        self.stats.impaired[f"delayed_{way}"] += 1
