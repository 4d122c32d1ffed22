"""Foxglove's well-known schemas, in JSON: the 3D scene (foxglove.SceneUpdate), the map
(foxglove.LocationFix) and log lines (foxglove.Log). Field names follow
github.com/foxglove/schemas; the jsonschemas written to the file describe only the parts used
here (Foxglove knows these schemas by name)."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence

import numpy as np

from protocol.geodetic import Origin, to_geodetic
from vehicle_sim.fence import Fence

SCENE_UPDATE = "foxglove.SceneUpdate"
LOCATION_FIX = "foxglove.LocationFix"
LOG = "foxglove.Log"
GEOJSON = "foxglove.GeoJSON"
FRAME_ID = "formation"
"""The scene's one frame: the shared local frame's x and y as they are, z up from the ground
(seen from above, x to the right and y up, as in the project's plots)."""

Point = tuple[float, float]
Point3 = tuple[float, float, float]
Colour = tuple[float, float, float, float]

VEHICLE = (0.12, 0.47, 0.71, 1.0)
GOAL = (0.17, 0.63, 0.17, 0.8)
SLOT = (0.5, 0.5, 0.5, 0.5)
ASSIGNMENT = (0.6, 0.6, 0.6, 0.8)
REFERENCE = (1.0, 0.5, 0.05, 0.9)
FENCE = (0.84, 0.15, 0.16, 0.9)
VEHICLE_SIZE = 2.0
GOAL_SIZE = 1.5
SLOT_SIZE = 1.0

_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
_NO_LIFETIME = {"sec": 0, "nsec": 0}
_PRIMITIVES = ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models")


def time(time_ns: int) -> dict:
    return {"sec": time_ns // 1_000_000_000, "nsec": time_ns % 1_000_000_000}


def _colour(c: Colour) -> dict:
    return {"r": c[0], "g": c[1], "b": c[2], "a": c[3]}


def _pose(p: Point3) -> dict:
    return {"position": {"x": p[0], "y": p[1], "z": p[2]}, "orientation": _IDENTITY}


def _shape(p: Point3, size: float, colour: dict) -> dict:
    """A SpherePrimitive or CubePrimitive (they have the same fields)."""
    return {"pose": _pose(p), "size": {"x": size, "y": size, "z": size}, "color": colour}


def _lines(
    pairs: Sequence[tuple[Point3, Point3]], colour: Colour, thickness_px: float, kind: int = 2
) -> dict:
    """A LinePrimitive of type LINE_LIST (2): one segment per pair (LINE_LOOP, 1: the first
    points of the pairs, in order, closed)."""
    ends = pairs if kind == 2 else [pair[:1] for pair in pairs]
    points = [{"x": p[0], "y": p[1], "z": p[2]} for pair in ends for p in pair]
    return {
        "type": kind,
        "pose": _pose((0.0, 0.0, 0.0)),
        "thickness": thickness_px,
        "scale_invariant": True,
        "points": points,
        "color": _colour(colour),
        "colors": [],
        "indices": [],
    }


def _label(p: Point3, text: str) -> dict:
    """A TextPrimitive that faces the camera, a little above and beside p."""
    pose = _pose((p[0] + VEHICLE_SIZE, p[1] + VEHICLE_SIZE, p[2]))
    return {
        "pose": pose,
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": _colour((0.1, 0.1, 0.1, 1.0)),
        "text": text,
    }


def _entity(time_ns: int, entity_id: str, **primitives: list) -> dict:
    entity = {
        "timestamp": time(time_ns),
        "frame_id": FRAME_ID,
        "id": entity_id,
        "lifetime": _NO_LIFETIME,
        "frame_locked": False,
        "metadata": [],
    }
    return entity | {name: primitives.get(name, []) for name in _PRIMITIVES}


def scene_update(
    time_ns: int,
    positions: Mapping[int, Point],
    goals: Mapping[int, Point],
    slots: Sequence[Point],
    references: Mapping[int, int],
    altitudes: Mapping[int, float],
    fence: Fence | None = None,
) -> dict:
    """Five entities, each replacing its previous version: vehicles (spheres with their system
    ids) at their altitudes, goals (cubes) at their vehicles' altitudes, slots (small grey
    spheres) at the vehicles' mean altitude, assignment lines (vehicle to goal) and reference
    lines (vehicle to its reference vehicle); a sixth, the fence (red loops on the ground and
    at its ceiling), if there is one."""
    vehicle, goal, slot = _colour(VEHICLE), _colour(GOAL), _colour(SLOT)
    at = {s: (*p, altitudes.get(s, 0.0)) for s, p in positions.items()}
    aims = {s: (*g, altitudes.get(s, 0.0)) for s, g in goals.items()}
    level = sum(p[2] for p in at.values()) / len(at) if at else 0.0
    assigned = [(at[s], g) for s, g in aims.items() if s in at]
    referenced = [(at[s], at[r]) for s, r in references.items() if {s, r} <= at.keys()]
    assignment = [_lines(assigned, ASSIGNMENT, 1.0)] if assigned else []
    reference = [_lines(referenced, REFERENCE, 2.0)] if referenced else []
    entities = [
        _entity(
            time_ns,
            "vehicles",
            spheres=[_shape(p, VEHICLE_SIZE, vehicle) for p in at.values()],
            texts=[_label(p, str(s)) for s, p in at.items()],
        ),
        _entity(time_ns, "goals", cubes=[_shape(p, GOAL_SIZE, goal) for p in aims.values()]),
        _entity(time_ns, "slots", spheres=[_shape((*p, level), SLOT_SIZE, slot) for p in slots]),
        _entity(time_ns, "assignment", lines=assignment),
        _entity(time_ns, "references", lines=reference),
    ]
    if fence is not None:
        entities.append(_entity(time_ns, "fence", lines=_fence_lines(fence)))
    return {"deletions": [], "entities": entities}


def _fence_lines(fence: Fence) -> list[dict]:
    """The fence's polygon as LINE_LOOPs on the ground and at its ceiling."""
    heights = [0.0] if fence.max_altitude is None else [0.0, fence.max_altitude]
    return [_lines([((x, y, z),) for x, y in fence.vertices], FENCE, 2.0, kind=1) for z in heights]


def geojson(fence: Fence, origin: Origin) -> dict:
    """A foxglove.GeoJSON of the fence's polygon (longitude, latitude around origin), for
    Foxglove's Map panel."""
    north, east = np.array((*fence.vertices, fence.vertices[0]), dtype=float).T
    latitude, longitude, _ = to_geodetic(origin, north, east, np.zeros_like(north))
    ring = [[lon, lat] for lon, lat in zip(longitude.tolist(), latitude.tolist(), strict=True)]
    polygon = {"type": "Polygon", "coordinates": [ring]}
    feature = {"type": "Feature", "geometry": polygon, "properties": {"name": "fence"}}
    return {"geojson": json.dumps({"type": "FeatureCollection", "features": [feature]})}


UNKNOWN_COVARIANCE = 0
"""foxglove.PositionCovarianceType UNKNOWN: the GCS does not know how accurate a position is."""


def location_fix(
    time_ns: int, frame_id: str, latitude: float, longitude: float, altitude: float
) -> dict:
    """A foxglove.LocationFix (degrees, metres above mean sea level), for Foxglove's Map panel."""
    return {
        "timestamp": time(time_ns),
        "frame_id": frame_id,
        "latitude": latitude,
        "longitude": longitude,
        "altitude": altitude,
        "position_covariance": [0.0] * 9,
        "position_covariance_type": UNKNOWN_COVARIANCE,
    }


LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4}
WARNING_EVENTS = frozenset({"vehicle_lost", "refused", "refused_input"})


def log(time_ns: int, kind: str, data: Mapping[str, object]) -> dict:
    """An event as a foxglove.Log line, for Foxglove's log panel."""
    details = ", ".join(f"{k}={_short(v)}" for k, v in data.items())
    return {
        "timestamp": time(time_ns),
        "level": LEVELS["warning" if kind in WARNING_EVENTS else "info"],
        "message": f"{kind}: {details}" if details else kind,
        "name": "formation-gcs",
        "file": "",
        "line": 0,
    }


def _short(value: object) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


# -- jsonschemas (the parts used above) --------------------------------------------------------

_NUMBER = {"type": "number"}
_VECTOR = {"type": "object", "properties": {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER}}
_QUATERNION = {
    "type": "object",
    "properties": {"x": _NUMBER, "y": _NUMBER, "z": _NUMBER, "w": _NUMBER},
}
_POSE = {"type": "object", "properties": {"position": _VECTOR, "orientation": _QUATERNION}}
_COLOUR = {
    "type": "object",
    "properties": {"r": _NUMBER, "g": _NUMBER, "b": _NUMBER, "a": _NUMBER},
}
_TIME = {
    "type": "object",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_SHAPE = {"type": "object", "properties": {"pose": _POSE, "size": _VECTOR, "color": _COLOUR}}
_LINE = {
    "title": "foxglove.LinePrimitive",
    "type": "object",
    "properties": {
        "type": {"type": "integer", "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"},
        "pose": _POSE,
        "thickness": _NUMBER,
        "scale_invariant": {"type": "boolean"},
        "points": {"type": "array", "items": _VECTOR},
        "color": _COLOUR,
        "colors": {"type": "array", "items": _COLOUR},
        "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}},
    },
}
_TEXT = {
    "title": "foxglove.TextPrimitive",
    "type": "object",
    "properties": {
        "pose": _POSE,
        "billboard": {"type": "boolean"},
        "font_size": _NUMBER,
        "scale_invariant": {"type": "boolean"},
        "color": _COLOUR,
        "text": {"type": "string"},
    },
}
_ENTITY = {
    "title": "foxglove.SceneEntity",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": _TIME,
        "frame_locked": {"type": "boolean"},
        "metadata": {"type": "array", "items": {"type": "object"}},
        "arrows": {"type": "array", "items": {"type": "object"}},
        "cubes": {"type": "array", "items": {"title": "foxglove.CubePrimitive", **_SHAPE}},
        "spheres": {"type": "array", "items": {"title": "foxglove.SpherePrimitive", **_SHAPE}},
        "cylinders": {"type": "array", "items": {"type": "object"}},
        "lines": {"type": "array", "items": _LINE},
        "triangles": {"type": "array", "items": {"type": "object"}},
        "texts": {"type": "array", "items": _TEXT},
        "models": {"type": "array", "items": {"type": "object"}},
    },
}
SCENE_UPDATE_SCHEMA = {
    "title": SCENE_UPDATE,
    "description": "An update to the entities displayed in a 3D scene",
    "type": "object",
    "properties": {
        "deletions": {"type": "array", "items": {"type": "object"}},
        "entities": {"type": "array", "items": _ENTITY},
    },
}
LOCATION_FIX_SCHEMA = {
    "title": LOCATION_FIX,
    "description": "A navigation satellite fix for any Global Navigation Satellite System",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "latitude": {"type": "number", "description": "Latitude in degrees"},
        "longitude": {"type": "number", "description": "Longitude in degrees"},
        "altitude": {"type": "number", "description": "Altitude in meters"},
        "position_covariance": {
            "type": "array",
            "items": _NUMBER,
            "minItems": 9,
            "maxItems": 9,
            "description": "m^2, East, North, Up, row-major",
        },
        "position_covariance_type": {
            "type": "integer",
            "description": "0 UNKNOWN, 1 APPROXIMATED, 2 DIAGONAL_KNOWN, 3 KNOWN",
        },
    },
}
GEOJSON_SCHEMA = {
    "title": GEOJSON,
    "description": "GeoJSON data for annotating maps",
    "type": "object",
    "properties": {
        "geojson": {"type": "string", "description": "GeoJSON data encoded as a string"}
    },
}
LOG_SCHEMA = {
    "title": LOG,
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {"type": "integer", "description": "1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR"},
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}
