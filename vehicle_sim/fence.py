"""The geofence: a simple polygon in the local plane (x north, y east, metres from the swarm's
origin) that setpoints, goals and moves must stay inside, and a ceiling above home. By default
the arena, a rectangle. A fence file is JSON, either local

    {"polygon": [[x, y], ..., [x0, y0]], "max_altitude": 120}

or GeoJSON (a Polygon, or a Feature or FeatureCollection holding one) in longitude, latitude,
converted around the origin, its ceiling in the feature's properties ("max_altitude"). Either
way the ring is closed (its last vertex repeats its first), as GeoJSON requires; holes are not
taken. Pure: no sockets, no clocks (`load_fence` reads the file)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from protocol.errors import InputError
from protocol.geodetic import Origin, to_local

ON_EDGE_M = 1e-6
"""A point this close to an edge is on the fence, so inside it (a setpoint on the arena's edge
is taken)."""


@dataclass(frozen=True)
class Fence:
    """vertices: the polygon's corners in order, not repeated; max_altitude: metres above home
    (None: no ceiling)."""

    vertices: tuple[tuple[float, float], ...]
    max_altitude: float | None = None

    def __post_init__(self) -> None:
        problem = polygon_problem(np.array(self.vertices, dtype=float).reshape(-1, 2))
        if problem is not None:
            raise InputError(f"fence: {problem}")
        ceiling = self.max_altitude
        if ceiling is not None and not (math.isfinite(ceiling) and ceiling > 0):
            raise InputError(f"fence: max_altitude must be a positive number of m, got {ceiling}")

    @classmethod
    def rectangle(cls, low: tuple[float, float], high: tuple[float, float]) -> Fence:
        """The arena: the rectangle between two corners."""
        corners = (*low, *high)
        if not all(math.isfinite(v) for v in corners):
            raise InputError(f"arena corners must be finite, got {low} and {high}")
        if not (low[0] < high[0] and low[1] < high[1]):
            raise InputError(f"arena: min {low} must be below max {high}")
        (x0, y0), (x1, y1) = low, high
        return cls(((x0, y0), (x1, y0), (x1, y1), (x0, y1)))

    def as_local(self) -> dict:
        """The fence in the module's local format (what `fence_from` reads back)."""
        ring = [list(v) for v in (*self.vertices, self.vertices[0])]
        return {"polygon": ring, "max_altitude": self.max_altitude}

    def contains(self, x: float, y: float) -> bool:
        """Whether (x, y) is inside the fence or on it; a point of a rectangle's (the arena's)
        by comparisons alone, as a vehicle checks every move it makes."""
        (x0, y0), (x1, y1) = self._box
        if not (x0 <= x <= x1 and y0 <= y <= y1):
            return False
        return self._rectangular or bool(self.inside(np.array([[x, y]]))[0])

    @cached_property
    def _box(self) -> tuple[tuple[float, float], tuple[float, float]]:
        corners = np.array(self.vertices)
        return tuple(corners.min(axis=0).tolist()), tuple(corners.max(axis=0).tolist())

    @cached_property
    def _rectangular(self) -> bool:
        """Whether the fence is its own bounding box (4 corners, each on the box's corners)."""
        (x0, y0), (x1, y1) = self._box
        return len(self.vertices) == 4 and all(
            x in (x0, x1) and y in (y0, y1) for x, y in self.vertices
        )

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Whether each point (rows x, y) is inside the fence or on it."""
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        a = np.array(self.vertices)
        b = np.roll(a, -1, axis=0)
        px, py = points[:, :1], points[:, 1:]
        crosses = (a[:, 1] > py) != (b[:, 1] > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_at = a[:, 0] + (py - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
        odd = np.count_nonzero(crosses & (px < x_at), axis=1) % 2 == 1
        return odd | (_edge_distance(points, a, b) <= ON_EDGE_M)

    def leaves(self, start: np.ndarray, end: np.ndarray) -> bool:
        """Whether the straight path from start to end goes outside the fence anywhere."""
        start, end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        a = np.array(self.vertices)
        b = np.roll(a, -1, axis=0)
        cuts = np.concatenate(([0.0, 1.0], _crossings(start, end, a, b)))
        cuts = np.unique(np.clip(cuts, 0.0, 1.0))
        middles = (cuts[:-1] + cuts[1:]) / 2
        along = start + np.concatenate((cuts, middles))[:, None] * (end - start)
        return not self.inside(along).all()


def polygon_problem(vertices: np.ndarray) -> str | None:
    """Why these corners are no simple polygon (None: they are one)."""
    if len(vertices) < 3:
        return f"a polygon needs at least 3 corners, got {len(vertices)}"
    if not np.isfinite(vertices).all():
        return "every corner must be two finite numbers"
    b = np.roll(vertices, -1, axis=0)
    if (np.linalg.norm(b - vertices, axis=1) == 0).any():
        return "two consecutive corners are the same point"
    k = len(vertices)
    for i in range(k):
        for j in range(i + 2, k):
            if i == 0 and j == k - 1:
                continue  # neighbours through the closing corner
            if _segments_meet(vertices[i], b[i], vertices[j], b[j]):
                return f"edges {i + 1} and {j + 1} cross: the polygon intersects itself"
    x, y = vertices[:, 0], vertices[:, 1]
    if abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))) < 1e-9:
        return "the polygon has no area"
    return None


def load_fence(path: str | Path, origin: Origin) -> Fence:
    """The fence in a file (the module's formats); InputError naming the file and the problem."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise InputError(f"cannot read fence {path}: {exc.strerror}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"fence {path} is not JSON: {exc}") from None
    try:
        return fence_from(data, origin)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


def fence_from(data: object, origin: Origin) -> Fence:
    """The fence a JSON document gives (the module's formats; InputError)."""
    if isinstance(data, dict) and "polygon" in data:
        ring, ceiling = _ring(data["polygon"]), data.get("max_altitude")
    else:
        polygon, properties = _geojson_polygon(data)
        ring, ceiling = _ring(polygon["coordinates"][0]), properties.get("max_altitude")
        north, east, _ = to_local(origin, ring[:, 1], ring[:, 0])
        ring = np.column_stack((north, east))
    if ceiling is not None and (not isinstance(ceiling, (int, float)) or isinstance(ceiling, bool)):
        raise InputError(f"fence: max_altitude must be a number, got {ceiling!r}")
    return Fence(tuple(map(tuple, ring[:-1].tolist())), ceiling)


def _geojson_polygon(data: object) -> tuple[dict, dict]:
    """The Polygon geometry of a GeoJSON object, and its feature's properties."""
    kind = data.get("type") if isinstance(data, dict) else None
    if kind == "FeatureCollection":
        features = data.get("features")
        if not isinstance(features, list) or len(features) != 1:
            raise InputError("fence: a FeatureCollection must hold exactly one feature")
        return _geojson_polygon(features[0])
    if kind == "Feature":
        polygon, _ = _geojson_polygon(data.get("geometry"))
        properties = data.get("properties")
        return polygon, properties if isinstance(properties, dict) else {}
    if kind == "Polygon" and isinstance(data.get("coordinates"), list) and data["coordinates"]:
        return data, {}
    raise InputError(
        'fence: expected {"polygon": [[x, y], ...]} or a GeoJSON Polygon, Feature or '
        "FeatureCollection of one polygon"
    )


def _ring(points: object) -> np.ndarray:
    """A closed ring of [x, y] pairs (GeoJSON's may carry an altitude: it is dropped)."""
    pairs = isinstance(points, list) and all(
        isinstance(p, list) and len(p) in (2, 3) and all(_number(v) for v in p) for p in points
    )
    if not pairs:
        raise InputError("fence: the polygon must be a list of [x, y] number pairs")
    ring = np.array([p[:2] for p in points], dtype=float).reshape(-1, 2)
    if len(ring) < 4 or not np.array_equal(ring[0], ring[-1]):
        raise InputError(
            "fence: the polygon is open: its ring must end at its first corner, with 3 others"
        )
    return ring


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _edge_distance(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Each point's distance (rows) to each edge a[i]-b[i] (columns)."""
    edge = b - a
    length2 = np.maximum((edge**2).sum(axis=1), 1e-300)
    rel = points[:, None, :] - a[None, :, :]
    t = np.clip((rel * edge).sum(axis=2) / length2, 0.0, 1.0)
    closest = a[None, :, :] + t[:, :, None] * edge[None, :, :]
    return np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1)


def _crossings(start: np.ndarray, end: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Where along start-end (0..1) it meets each edge it meets, at one point."""
    d, e = end - start, b - a
    denominator = d[0] * e[:, 1] - d[1] * e[:, 0]
    rel = a - start
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (rel[:, 0] * e[:, 1] - rel[:, 1] * e[:, 0]) / denominator
        u = (rel[:, 0] * d[1] - rel[:, 1] * d[0]) / denominator
    meets = (denominator != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    return t[meets]


def _segments_meet(p1: np.ndarray, p2: np.ndarray, q1: np.ndarray, q2: np.ndarray) -> bool:
    """Whether two closed segments share a point."""

    def side(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    def within(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> bool:
        return bool((np.minimum(a, b) <= c).all() and (c <= np.maximum(a, b)).all())

    d1, d2, d3, d4 = side(q1, q2, p1), side(q1, q2, p2), side(p1, p2, q1), side(p1, p2, q2)
    if ((d1 > 0) != (d2 > 0)) and ((d3 > 0) != (d4 > 0)) and d1 and d2 and d3 and d4:
        return True
    return any(
        d == 0 and within(s, t, c)
        for d, s, t, c in ((d1, q1, q2, p1), (d2, q1, q2, p2), (d3, p1, p2, q1), (d4, p1, p2, q2))
    )
