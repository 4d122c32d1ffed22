"""Periodic deadlines for the processes' loops (heartbeats, telemetry, slots)."""


class Timer:
    """A periodic deadline that keeps its rate: when late it skips, it does not burst."""

    def __init__(self, first: float) -> None:
        self.next = first

    def due(self, now: float, period: float | None) -> bool:
        if period is None or now < self.next:
            return False
        self.next += period
        if self.next < now:
            self.next = now + period
        return True
