"""Frames out of a link's datagrams: each peer's own parser; every frame accepted (its system's
address learned) or counted as dropped, and shown to the frame hook either way.

Each datagram holds whole frames: a frame cut off at the end of a datagram is counted as
truncated and dropped, and never joins with the next datagram from that peer. MAVLink 1 frames
are accepted (ArduPilot may send its first ones so) unless the link signs: a MAVLink 1 frame
cannot carry a signature.
"""

import logging
from collections.abc import Collection
from dataclasses import dataclass

from protocol.address import SockAddr
from protocol.mavlink import MAVLinkMessage, dialect, frame_header
from protocol.peers import AddressBook
from protocol.signing import Parser
from protocol.stats import Tally

logger = logging.getLogger(__name__)

_MARKER_V2 = 0xFD
_BAD_DATA_REASONS = (("Bad prefix", "bad_prefix"), ("CRC", "bad_crc"), ("incompat", "bad_flags"))


@dataclass(frozen=True, slots=True)
class Received:
    """An accepted frame: the decoded message, the address it came from, the time it arrived,
    and the network (the link's `network`) it came in on."""

    msg: MAVLinkMessage
    peer: SockAddr
    time_s: float
    network: int = 0


class Receiver:
    """The receiving side of a link whose own frames mav packs (its system, component and
    signing state: one replay state for the whole link). ``allowed``, if given, is the only
    system ids it accepts."""

    def __init__(
        self,
        mav: dialect.MAVLink,
        tally: Tally,
        book: AddressBook,
        allowed: Collection[int] | None,
        network: int,
    ) -> None:
        self._mav = mav
        self._tally = tally
        self._stats = tally.stats
        self._book = book
        self._allowed = None if allowed is None else frozenset(allowed)
        self._network = network
        self._parsers: dict[SockAddr, Parser] = {}

    def datagram(self, data: bytes, peer: SockAddr, now: float, out: list[Received]) -> None:
        """Parse a datagram from peer, which arrived at now; the frames accepted join out."""
        self._stats.rx_datagrams += 1
        self._stats.rx_bytes += len(data)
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
            self._frame(m, parser, peer, now, out)
            chunk = b""
        if consumed < len(data):  # a partial frame is left: drop it and start the peer afresh
            self._drop(now, peer, data[consumed:], reason)
            self._parsers[peer] = self._new_parser()

    def _new_parser(self) -> Parser:
        parser = Parser(None, srcSystem=self._mav.srcSystem, srcComponent=self._mav.srcComponent)
        parser.robust_parsing = True
        parser.signing = self._mav.signing  # one replay state and timestamp for the whole link
        return parser

    def _frame(
        self, m: MAVLinkMessage, parser: Parser, peer: SockAddr, now: float, out: list[Received]
    ) -> None:
        raw = bytes(m.get_msgbuf())
        if isinstance(m, dialect.MAVLink_bad_data):
            if m.reason == "Invalid signature":
                if not (raw[0] == _MARKER_V2 and raw[2] & dialect.MAVLINK_IFLAG_SIGNED):
                    self._stats.unsigned += 1
                elif parser.signature_fault == "replayed":
                    self._stats.replayed += 1
                else:
                    self._stats.bad_signature += 1
                self._tally.show("rx", now, peer, raw, None)
            else:
                self._drop(now, peer, raw, _classify(m.reason))
            return
        if isinstance(m, dialect.MAVLink_unknown):
            self._stats.unknown_msgid[frame_header(raw).msgid] += 1
            self._tally.show("rx", now, peer, raw, None)
            return
        sysid = m.get_srcSystem()
        if self._allowed is not None and sysid not in self._allowed:
            self._stats.unknown_system[sysid] += 1
            self._tally.show("rx", now, peer, raw, None)
            return
        self._book.learn(sysid, peer, now)
        self._stats.rx[m.get_type()] += 1
        self._tally.show("rx", now, peer, raw, m)
        out.append(Received(m, peer, now, self._network))

    def _drop(self, now: float, peer: SockAddr, raw: bytes, reason: str) -> None:
        self._stats.malformed[reason] += 1
        self._tally.show("rx", now, peer, raw, None)


def _classify(reason: str) -> str:
    """Short counter key for a pymavlink bad-data reason."""
    return next((key for needle, key in _BAD_DATA_REASONS if needle in reason), "bad_frame")
