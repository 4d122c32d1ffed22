"""A link's socket as a bad radio: it loses and delays datagrams both ways, as the impairment's
model says (`protocol.impair`).

An impaired socket carries one frame a datagram: each frame sent meets its own fate, whatever
batch it was sent in. Delays are in real (monotonic) seconds: held datagrams leave and arrive
whenever the socket is used (sendto, recvfrom), and a wait ends when the next is due.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

from protocol.address import SockAddr
from protocol.impair import Channel, Impairment
from protocol.stats import Frame, Tally

if TYPE_CHECKING:
    from protocol.udp import FrameSocket


class ImpairedSocket:
    """inner with the impairment's loss and delay, its random streams keyed by system (the
    link's swarm-wide id); what it loses or holds is reported to tally."""

    def __init__(
        self, inner: FrameSocket, impairment: Impairment, system: int, tally: Tally
    ) -> None:
        self._inner = inner
        self._tally = tally
        self._out: Channel[tuple[Frame, SockAddr]] = Channel(impairment, system, "out")
        self._in: Channel[tuple[bytes, SockAddr]] = Channel(impairment, system, "in")
        self._ready: deque[tuple[bytes, SockAddr]] = deque()
        """Datagrams held on the way in that are due, in the order they are delivered."""

    @property
    def in_flight(self) -> int:
        """Datagrams held back, both ways."""
        return len(self._out) + len(self._in) + len(self._ready)

    def sendto(self, frames: Sequence[Frame], addr: SockAddr, now: float) -> None:
        """Each frame in a datagram of its own, sent now, lost or held as its fate says (the
        datagrams due go first)."""
        self._send_due()
        for frame in frames:
            delay = self._out.fate()
            if delay is None:
                self._tally.lost("out", frame[0], addr, now)
            elif delay > 0.0:
                self._tally.held("out")
                self._out.hold(time.monotonic() + delay, (frame, addr))
            else:
                self._inner.sendto([frame], addr, now)

    def recvfrom(self) -> tuple[bytes, SockAddr]:
        """The next datagram through the impairment: those arriving that it lets through at
        once, then those held that are due; BlockingIOError when there is none."""
        self._send_due()
        while not self._ready:
            try:
                data, peer = self._inner.recvfrom()
            except BlockingIOError:
                self._ready.extend(self._in.due(time.monotonic()))
                if not self._ready:
                    raise
                break
            delay = self._in.fate()
            if delay is None:
                self._tally.lost("in", data, peer, self._tally.clock())
            elif delay > 0.0:
                self._tally.held("in")
                self._in.hold(time.monotonic() + delay, (data, peer))
            else:
                return data, peer
        return self._ready.popleft()

    def wait(self, deadline: float | None) -> None:
        """Wait until a datagram arrives, one held is due, or deadline (time.monotonic)."""
        if self._ready:
            return
        dues = [t for t in (deadline, self._out.next_due, self._in.next_due) if t is not None]
        self._inner.wait(min(dues) if dues else None)

    def _send_due(self) -> None:
        for frame, addr in self._out.due(time.monotonic()):
            self._inner.sendto([frame], addr, self._tally.clock())

    def fileno(self) -> int:
        return self._inner.fileno()

    def getsockname(self) -> SockAddr:
        return self._inner.getsockname()

    def getsockopt(self, level: int, option: int) -> int:
        return self._inner.getsockopt(level, option)

    def close(self) -> None:
        self._inner.close()
