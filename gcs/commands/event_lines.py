"""The station's events as lines on a terminal: one JSON line each, or a line per step."""

from __future__ import annotations

import json
import math
from collections import Counter
from typing import TextIO

from gcs.station.observer import EventKind, NullObserver
from protocol.mavlink import vehicle_name

REPEAT_S = 10.0
"""A vehicle's STATUSTEXT said again within this long is not printed again."""


class EventLines(NullObserver):
    """Writes each event as one JSON line: {"time_s": ..., "event": kind, ...data}."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        print(json.dumps({"time_s": time_s, "event": kind} | data), file=self._stream, flush=True)


class ProgressLines(NullObserver):
    """A line per step, for a person watching: vehicles found or lost, phases started and
    finished with their figures."""

    def __init__(self, stream: TextIO, prefix: str) -> None:
        self._stream = stream
        self._prefix = prefix
        self._found: set[int] = set()
        self._said: dict[tuple[int, str], float] = {}
        """When each vehicle's each STATUSTEXT was last printed."""

    def event(self, time_s: float, kind: EventKind, data: dict) -> None:
        line = self._line(kind, data, time_s)
        if line:
            print(f"{self._prefix}: {line}", file=self._stream, flush=True)

    def _line(self, kind: EventKind, data: dict, time_s: float) -> str | None:
        name = vehicle_name(data["vehicle"]) if "vehicle" in data else None
        if kind == EventKind.VEHICLE_FOUND:
            self._found.add(data["vehicle"])
            return f"vehicle {name} found ({len(self._found)} so far)"
        if kind == EventKind.VEHICLE_LOST:
            return f"vehicle {name} lost (silent {data['silent_s']:.1f} s)"
        if kind == EventKind.VEHICLE_EXITED:
            return f"vehicle {name} process exited with status {data['status']}"
        if kind == EventKind.VEHICLE_ADMITTED:
            return f"vehicle {name} admitted"
        if kind == EventKind.VEHICLE_KIND:
            return f"vehicle {name} is a stock {data['kind']} autopilot: hosting its rule"
        if kind == EventKind.VEHICLE_REFUSED:
            return f"vehicle {name} left out: {data['reason']}"
        if kind == EventKind.VEHICLE_WAITING:
            waits = f"waits for {data['waiting_for']}, {data['waited_s']:.0f} s"
            return f"vehicle {name} ({data['kind']}) {waits}"
        if kind == EventKind.LANDED:
            down, up = len(data["landed"]), len(data["not_landed"])
            late = f", {up} not landed" if up else ""
            return f"{down} vehicle(s) landed and disarmed in {data['after_s']:.1f} s{late}"
        if kind == EventKind.VEHICLE_HOME:
            return f"vehicle {name} home after {data['flown_s']:.1f} s: landing"
        if kind == EventKind.VEHICLE_STATUS:
            said = (data["vehicle"], data["text"])
            if time_s - self._said.get(said, -math.inf) < REPEAT_S:
                return None  # an autopilot repeats its refusals each time it is asked
            self._said[said] = time_s
            return f"vehicle {name}: {data['text']}"
        if kind == EventKind.REPLANNED:
            gone = {"lost": [k for k in data["lost"] if k not in data["left"]]}
            changes = [
                f"{what} {', '.join(map(vehicle_name, keys))}"
                for what, keys in (gone | {k: data[k] for k in ("left", "admitted")}).items()
                if keys
            ]
            how = "flying on with empty slots" if data["hole"] else "planning again"
            return f"{', '.join(changes)}: {how} for {data['vehicles']} vehicles"
        if kind == EventKind.SLOT_RATE:
            return data["text"]
        if kind == EventKind.COMMAND_ANSWERED:
            return f"operator ({data['sender']}): {data['command']}: {_answered(data)}"
        if kind == EventKind.PHASE_STARTED:
            return f"phase {data['phase']} ({data['name']}) started"
        if kind == EventKind.PHASE_FINISHED:
            outcome = "reached" if data["reached"] else "NOT reached"
            if data.get("interrupted"):
                outcome = "interrupted"
            return (
                f"phase {data['phase']} ({data['name']}) {outcome} in {data['slots']} slots, "
                f"{data['wall_s']:.1f} s, {data['collisions']} collisions"
            )
        return None


def _answered(data: dict) -> str:
    """What the vehicles answered an operator's command, in a few words."""
    if data["error"]:
        return f"not taken: {data['error']}"
    results = data["results"]
    counts = Counter(answer["result"] for answer in results.values())
    said = ", ".join(f"{count} {result}" for result, count in sorted(counts.items())) or "done"
    reasons = sorted({a["reason"] for a in results.values() if "reason" in a})
    return said + (f" ({'; '.join(reasons)})" if reasons else "")
