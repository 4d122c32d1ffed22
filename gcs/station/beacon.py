"""The station's streams on a thread of their own, whatever its loop is doing (planning,
relaying a thousand states, starved of the CPU): every HEARTBEAT_PERIOD_S a GCS HEARTBEAT and, in
real time, the slot clock (FORMATION_CLOCK) to every vehicle of every network, in one datagram
per address; and every KEEP_PERIOD_S the setpoints streamed to the vehicles, each again once it
is due. A vehicle holds when it hears nothing of its station for its GCS timeout, or no setpoint
for its setpoint timeout (docs/processes.md#overload)."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Sequence

from protocol.mavlink import HEARTBEAT_PERIOD_S, MAVLinkMessage
from protocol.networks import Networks
from protocol.timers import Timer

KEEP_PERIOD_S = 0.1
"""How often the thread looks for setpoints due again."""
SWITCH_INTERVAL_S = 0.0005
"""The interpreter's thread switch interval while a beacon runs. Every sendto gives up the GIL,
and taking it back from a loop busy on the CPU waits out the switch interval: at Python's 5 ms,
250 setpoints took up to 1.3 s to send, longer than a vehicle's setpoint timeout."""


class Beacon:
    """Beats `messages()` to everyone on `networks` every `period` seconds, the first at once,
    and calls `keep()` every KEEP_PERIOD_S, between `start` and `stop`."""

    def __init__(
        self,
        networks: Networks,
        messages: Callable[[], Sequence[MAVLinkMessage]],
        keep: Callable[[], None] = lambda: None,
        period: float = HEARTBEAT_PERIOD_S,
    ) -> None:
        self.networks, self.messages, self.keep, self.period = networks, messages, keep, period
        self.beats = 0
        self._stopped = threading.Event()
        self._thread = threading.Thread(target=self._run, name="station beacon", daemon=True)

    def start(self) -> None:
        sys.setswitchinterval(min(sys.getswitchinterval(), SWITCH_INTERVAL_S))
        self._thread.start()

    def stop(self) -> None:
        self._stopped.set()
        if self._thread.is_alive():
            self._thread.join()

    def beat(self) -> None:
        self.networks.broadcast(*self.messages())
        self.beats += 1

    def _run(self) -> None:
        beat = Timer(time.monotonic())
        while True:
            if beat.due(time.monotonic(), self.period):
                self.beat()
            self.keep()
            if self._stopped.wait(KEEP_PERIOD_S):
                return
