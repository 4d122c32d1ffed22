"""The real-time slot rate a station keeps, as a pure state machine over the times its slots
ended and the share of the CPU it used: the rate it was given at most, lowered when it falls
behind real time, raised again when it has room (docs/processes.md#overload).

A station falls behind when a slot takes longer than its period: the frames of a thousand
vehicles take longer to read, relay and sample than the slot lasts, or another process takes
the CPU. The vehicles decide at the station's rate (FORMATION_CLOCK), so a slower clock means
fewer frames a second for everyone, and the same rule per slot.
"""

from __future__ import annotations

import statistics
from collections import deque
from dataclasses import dataclass
from itertools import pairwise

from vehicle_sim.rates import SLOT_RATES

WINDOW_S = 10.0
"""The station judges whether it keeps up on its last slots of this many seconds (a phase's
start, its orders and every vehicle's new state at once, is a burst of a few seconds; its
vehicles' failsafes do not wait on the judgement: `gcs.station.beacon`)..."""
WINDOW_SLOTS = 5
"""...and at least this many slots: a slow clock is judged on whole slots."""
BEHIND = 0.2
"""The window's median slot this much longer than its period (a fifth of real time lost): lower
the rate to what the station managed."""
ON_TIME = 0.05
"""The window's median slot at most this much longer than its period: the station keeps up."""
ROOM = 0.5
"""Raise the rate only if the station's share of the CPU stays under this. Not all of its load
grows with the rate (a vehicle's beat and telemetry do not): a raise it cannot keep is taken
back, and the next waits twice as long."""
RAISE_AFTER_S = WINDOW_S
"""Seconds at a rate, the station keeping up with room to spare, before it goes one step up (a
full window of the rate's own slots); doubled each time a raise had to be taken back, so that a
station starved by another process does not see-saw, and back to this once a raise held."""
MAX_RAISE_AFTER_S = 160.0


@dataclass(frozen=True)
class PaceChange:
    """The slot rate changed: the new rate, and how far behind real time the station was
    (0 when it had room to go faster)."""

    rate: float
    behind: float

    @property
    def text(self) -> str:
        """e.g. "station 40% behind real time: 3 slots/s"."""
        if self.behind > 0:
            return f"station {self.behind:.0%} behind real time: {self.rate:g} slots/s"
        return f"station has room: {self.rate:g} slots/s"


class Pace:
    """The slot rate, at most `chosen`. `slot_ended` is told when each slot ended (monotonic
    seconds) and the station's CPU time by then, and answers a PaceChange when the rate
    changes. A rate is judged on a full window of its own slots."""

    def __init__(self, chosen: float) -> None:
        self.chosen = self.rate = chosen
        self._ends: deque[float] = deque()
        self._mark: tuple[float, float] | None = None
        """(wall, CPU) seconds when the rate last changed or a raise was last weighed."""
        self._raise_after_s = RAISE_AFTER_S
        self._raised = False

    @property
    def period(self) -> float:
        return 1.0 / self.rate

    @property
    def window_slots(self) -> int:
        """How many slots the window holds at the current rate."""
        return max(WINDOW_SLOTS, round(WINDOW_S * self.rate))

    def slot_ended(self, now: float, cpu_s: float) -> PaceChange | None:
        self._ends.append(now)
        if self._mark is None:
            self._mark = (now, cpu_s)
        while len(self._ends) > self.window_slots + 1:
            self._ends.popleft()
        if len(self._ends) <= self.window_slots:
            return None
        behind = self._behind()
        if behind >= BEHIND:
            return self._lower(behind, now, cpu_s)
        last = self._ends[-1] - self._ends[-2]
        kept = behind <= ON_TIME and last <= 1.5 * self.period  # not a slot just ended late
        if kept and self._raised:  # the last raise held a full window: no see-saw to fear
            self._raised, self._raise_after_s = False, RAISE_AFTER_S
        due = now - self._mark[0] >= self._raise_after_s
        if kept and due and self.rate < self.chosen:
            return self._raise(now, cpu_s)
        return None

    def _behind(self) -> float:
        """The share of real time lost by the window's median slot: one stall (a long plan, a
        paused process) is not a load to slow down for."""
        taken = statistics.median(b - a for a, b in pairwise(self._ends))
        return max(0.0, 1.0 - self.period / taken) if taken > 0 else 0.0

    def _lower(self, behind: float, now: float, cpu_s: float) -> PaceChange | None:
        """The fastest rate the station managed, at least one step down; after a raise, the
        rate before it (what queued while it tried is no measure of the slower rate)."""
        managed = self.rate * (1.0 - behind) * (1 + 1e-9)  # a rate just kept is kept
        slower = [r for r in SLOT_RATES if r < self.rate]
        if not slower:
            return None
        if self._raised:
            self.rate = slower[0]
            self._raise_after_s = min(2 * self._raise_after_s, MAX_RAISE_AFTER_S)
        else:
            self.rate = next((r for r in slower if r <= managed), slower[-1])
        self._raised = False
        self._restart(now, cpu_s)
        return PaceChange(self.rate, behind)

    def _raise(self, now: float, cpu_s: float) -> PaceChange | None:
        """One step up, if the station's share of the CPU since the last change leaves room
        (else it is weighed again as long after)."""
        faster = min([r for r in SLOT_RATES if r > self.rate] + [self.chosen])
        wall, cpu = now - self._mark[0], cpu_s - self._mark[1]
        roomy = wall > 0 and cpu / wall < ROOM
        self._mark = (now, cpu_s)
        if not roomy:
            return None
        self.rate, self._raised = faster, True
        self._restart(now, cpu_s)
        return PaceChange(self.rate, 0.0)

    def _restart(self, now: float, cpu_s: float) -> None:
        """A new rate: judged on its own slots from now."""
        self._ends.clear()
        self._ends.append(now)
        self._mark = (now, cpu_s)
