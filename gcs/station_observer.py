"""What the ground station tells an observer (a recorder, a display): every frame, its events,
and the scene once per slot. The default observer does nothing."""

from __future__ import annotations

import json
from typing import Protocol, TextIO

from protocol.address import SockAddr
from protocol.link import Direction
from protocol.mavlink import MAVLinkMessage

Point = tuple[float, float]

EVENT_KINDS = (
    "vehicle_found",
    "vehicle_lost",
    "plan_computed",
    "phase_started",
    "phase_finished",
    "refused_input",
)


class Observer(Protocol):
    """The station calls these; times are Unix seconds (the link's clock)."""

    def frame(
        self,
        direction: Direction,
        time_s: float,
        peer: SockAddr,
        raw: bytes,
        msg: MAVLinkMessage | None,
    ) -> None:
        """Every frame received (msg None if the link dropped it) or sent: the Link's on_frame."""

    def event(self, time_s: float, kind: str, data: dict) -> None:
        """One of EVENT_KINDS with JSON-ready data."""

    def scene(
        self,
        time_s: float,
        positions: dict[int, Point],
        goals: dict[int, Point],
        slots: list[Point],
        references: dict[int, int],
    ) -> None:
        """Once per slot: positions as reported and goals by system id, the formation's slots in
        the local frame, and each follower's reference system id (leader mode)."""

    def close(self) -> None:
        """The station is done."""


class NullObserver:
    """Observes nothing."""

    def frame(self, direction, time_s, peer, raw, msg) -> None:
        pass

    def event(self, time_s: float, kind: str, data: dict) -> None:
        pass

    def scene(self, time_s, positions, goals, slots, references) -> None:
        pass

    def close(self) -> None:
        pass


class EventLines(NullObserver):
    """Writes each event as one JSON line: {"time_s": ..., "event": kind, ...data}."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def event(self, time_s: float, kind: str, data: dict) -> None:
        print(json.dumps({"time_s": time_s, "event": kind} | data), file=self._stream, flush=True)


class ProgressLines(NullObserver):
    """A line per step, for a person watching: vehicles found or lost, phases started and
    finished with their figures."""

    def __init__(self, stream: TextIO, prefix: str) -> None:
        self._stream = stream
        self._prefix = prefix
        self._found: set[int] = set()

    def event(self, time_s: float, kind: str, data: dict) -> None:
        line = self._line(kind, data)
        if line:
            print(f"{self._prefix}: {line}", file=self._stream, flush=True)

    def _line(self, kind: str, data: dict) -> str | None:
        if kind == "vehicle_found":
            self._found.add(data["sysid"])
            return f"vehicle {data['sysid']} found ({len(self._found)} so far)"
        if kind == "vehicle_lost":
            return f"vehicle {data['sysid']} lost (silent {data['silent_s']:.1f} s)"
        if kind == "phase_started":
            return f"phase {data['phase']} ({data['name']}) started"
        if kind == "phase_finished":
            outcome = "reached" if data["reached"] else "NOT reached"
            return (
                f"phase {data['phase']} ({data['name']}) {outcome} in {data['slots']} slots, "
                f"{data['wall_s']:.1f} s, {data['collisions']} collisions"
            )
        return None


class Observers:
    """Several observers as one: each call goes to every one, in order."""

    def __init__(self, *observers: Observer) -> None:
        self._observers = observers

    def frame(self, direction, time_s, peer, raw, msg) -> None:
        for observer in self._observers:
            observer.frame(direction, time_s, peer, raw, msg)

    def event(self, time_s: float, kind: str, data: dict) -> None:
        for observer in self._observers:
            observer.event(time_s, kind, data)

    def scene(self, time_s, positions, goals, slots, references) -> None:
        for observer in self._observers:
            observer.scene(time_s, positions, goals, slots, references)

    def close(self) -> None:
        for observer in self._observers:
            observer.close()
