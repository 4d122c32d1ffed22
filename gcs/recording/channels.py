"""What the recording's JSON channels carry for an event and for a scene, as (topic, document):
written to the file by the writer process, served live by gcs/live."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

import numpy as np

from gcs.recording import foxglove, schemas
from gcs.recording.wire import EVENTS_TOPIC, FENCE_TOPIC, LOG_TOPIC, SCENE_3D_TOPIC, SCENE_TOPIC
from protocol.geodetic import Origin, to_geodetic
from vehicle_sim.fence import Fence

Point = tuple[float, float]
Message = tuple[str, object]
"""A channel's topic and one message's document."""

SCHEMAS = {
    EVENTS_TOPIC: schemas.EVENT,
    LOG_TOPIC: foxglove.LOG_SCHEMA,
    SCENE_TOPIC: schemas.SCENE,
    SCENE_3D_TOPIC: foxglove.SCENE_UPDATE_SCHEMA,
    FENCE_TOPIC: foxglove.GEOJSON_SCHEMA,
}
"""The jsonschema (its title names it) of every channel an event or a scene goes to, except
the vehicles' locations (see schema_of)."""


def location_topic(vehicle: int) -> str:
    """A vehicle's foxglove.LocationFix channel: one each, since Foxglove's Map panel colours
    its points by topic."""
    return f"/vehicle/{vehicle}/location"


def schema_of(topic: str) -> dict:
    """The jsonschema of a channel an event or a scene goes to (SCHEMAS', else a location's)."""
    return SCHEMAS.get(topic, foxglove.LOCATION_FIX_SCHEMA)


def encode(document: object) -> bytes:
    """A message's JSON (NaN and infinities refused: jsonable has made them strings)."""
    return json.dumps(document, separators=(",", ":"), allow_nan=False).encode()


def event_messages(time_ns: int, kind: str, data: Mapping[str, object]) -> list[Message]:
    """An event on /events, and as a log line on /log."""
    return [
        (EVENTS_TOPIC, {"kind": kind, "data": data}),
        (LOG_TOPIC, foxglove.log(time_ns, kind, data)),
    ]


def scene_messages(
    time_ns: int,
    positions: Mapping[int, Point],
    goals: Mapping[int, Point],
    slots: Sequence[Point],
    references: Mapping[int, int],
    altitudes: Mapping[int, float],
    fence: Fence | None,
    origin: Origin,
) -> list[Message]:
    """A time slot as data on /formation/scene, and for Foxglove's 3D panel on /scene (the
    vehicles at their altitudes); the fence, if there is one, in the scene and for the Map
    panel on /fence (with every scene, so that a viewer that seeks finds it)."""
    compact = {
        "positions": [
            {"system": s, "x": p[0], "y": p[1], "z": altitudes.get(s, 0.0)}
            for s, p in positions.items()
        ],
        "goals": [{"system": s, "x": p[0], "y": p[1]} for s, p in goals.items()],
        "slots": [{"x": p[0], "y": p[1]} for p in slots],
        "references": [{"system": s, "reference": r} for s, r in references.items()],
    }
    update = foxglove.scene_update(time_ns, positions, goals, slots, references, altitudes, fence)
    drawn = [] if fence is None else [(FENCE_TOPIC, foxglove.geojson(fence, origin))]
    return [(SCENE_TOPIC, compact), (SCENE_3D_TOPIC, update), *drawn]


def location_messages(
    time_ns: int, positions: Mapping[int, Point], origin: Origin, altitudes: Mapping[int, float]
) -> list[Message]:
    """Each vehicle's position as a foxglove.LocationFix on its own topic: latitude and
    longitude around the station's origin (protocol.geodetic), at its altitude above the
    origin's."""
    if not positions:
        return []
    north, east = np.array(list(positions.values()), dtype=float).T
    down = -np.array([altitudes.get(s, 0.0) for s in positions], dtype=float)
    latitude, longitude, altitude = to_geodetic(origin, north, east, down)
    geodetic = zip(positions, latitude.tolist(), longitude.tolist(), altitude.tolist(), strict=True)
    return [
        (location_topic(s), foxglove.location_fix(time_ns, f"vehicle/{s}", lat, lon, alt))
        for s, lat, lon, alt in geodetic
    ]
