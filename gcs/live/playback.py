"""A recording served to a live view at its own pace (`formation replay FILE --live`), so that a
past run looks as it did live."""

from __future__ import annotations

import time
from collections.abc import Callable

from gcs.live.server import LiveView
from gcs.recording.reader import Event, Recording, Scene
from gcs.recording.wire import RawFrame

SETTLE_S = 0.5
"""After the first subscription, the time left for a client's others (Foxglove subscribes
panel by panel)."""

Item = RawFrame | Event | Scene
_ORDER = {RawFrame: 0, Event: 1, Scene: 2}
"""At one time: frames, then events, then the scene, as the station calls its observer."""


def timeline(recording: Recording) -> list[Item]:
    """The recording's frames, events and scenes in time order."""
    items = [*recording.frames, *recording.events, *recording.scenes]
    return sorted(items, key=lambda item: (item.time_ns, _ORDER[type(item)]))


def serve_recording(
    recording: Recording, live: LiveView, speed: float, say: Callable[[str], None]
) -> None:
    """Wait until a client subscribes, serve the recording at its pace divided by speed, then
    stop the server; say a line at each step."""
    say(f"waiting for a Foxglove client to subscribe at {live.url}")
    live.wait_for_subscriptions()
    time.sleep(SETTLE_S)
    try:
        served = play(recording, live, speed, say)
    finally:
        live.close()
    say(f"served {served} frames, events and scenes")


def play(recording: Recording, live: LiveView, speed: float, say: Callable[[str], None]) -> int:
    """Serve every item at its recorded time divided by speed (after the first); say a line as
    each phase starts. Returns the number of items served."""
    items = timeline(recording)
    if not items:
        return 0
    start, first = time.monotonic(), items[0].time_ns
    span = (items[-1].time_ns - first) / 1e9 / speed
    say(f"serving {len(items)} frames, events and scenes over {span:.1f} s")
    for item in items:
        wait = start + (item.time_ns - first) / 1e9 / speed - time.monotonic()
        if wait > 0:
            time.sleep(wait)
        _serve(live, item)
        if isinstance(item, Event) and item.kind == "phase_started":
            at = (item.time_ns - recording.start_ns) / 1e9
            phase, name = item.data.get("phase", "?"), item.data.get("name", "?")
            say(f"{at:.1f} s: phase {phase} ({name}) started")
    return len(items)


def _serve(live: LiveView, item: Item) -> None:
    if isinstance(item, RawFrame):
        live.frame_at(item.time_ns, item.flags, item.peer, item.data)
    elif isinstance(item, Event):
        live.event_at(item.time_ns, item.kind, item.data)
    else:
        live.scene_at(
            item.time_ns, item.positions, item.goals, item.slots, item.references, item.altitudes
        )
