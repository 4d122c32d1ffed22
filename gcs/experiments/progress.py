"""A progress line on stderr: redrawn in place on a terminal, a line per tenth otherwise."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Counts finished trials of one labelled batch and reports them."""

    def __init__(self, label: str, total: int, stream: TextIO | None = None) -> None:
        self.label, self.total, self.done = label, total, 0
        self.stream = sys.stderr if stream is None else stream
        self.live = self.stream.isatty()
        self.started = time.monotonic()
        self._tenths = 0
        self._width = 0  # of the line last drawn in place, to blank what a shorter one leaves

    def advance(self) -> None:
        self.done += 1
        tenths = 10 * self.done // max(self.total, 1)
        if self.live:
            line = self.line()
            self.stream.write("\r" + line.ljust(self._width))
            self._width = len(line)
        elif tenths > self._tenths:
            self.stream.write(self.line() + "\n")
        self._tenths = tenths
        if self.live and self.done == self.total:
            self.stream.write("\n")
        self.stream.flush()

    def line(self) -> str:
        """e.g. `bias a  [#######.............]  350/1000  35%  12 s, about 22 s left`."""
        fraction = self.done / max(self.total, 1)
        bar = "#" * round(20 * fraction)
        elapsed = time.monotonic() - self.started
        left = elapsed / fraction - elapsed if fraction else float("nan")
        return (
            f"{self.label}  [{bar:<20}]  {self.done}/{self.total}  {100 * fraction:3.0f}%  "
            f"{elapsed:.0f} s, about {left:.0f} s left"
        )
