"""Formations: slot layouts centred on the origin, with a leading slot (paper section VII).

Coordinates are a local plane (x forward/north, y right/east, metres). Every shape's "front" is
+x; its leading slot is the slot furthest forward (the apex of the triangle, a corner of the
square). A circle, square or triangle whose slots would come closer than `MIN_SPACING` has them
that far apart along its outline instead, the outline enlarged if it is too short for them
(docs/follower-rule.md#dense-formations).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from gcs.planning.pointfile import read_points
from protocol.errors import InputError
from vehicle_sim.params import RuleParams

MIN_SPACING = RuleParams().safety + 2 * RuleParams().ring_width
"""The closest two slots may be (9.69 m): two vehicles anywhere in their innermost rings, a ring
width from their slots, are then still the safety distance apart, so each can settle beside the
other (docs/follower-rule.md#dense-formations)."""


@dataclass(frozen=True)
class Formation:
    """n slots (an n x 2 array with sum 0) and the index of the leading slot."""

    name: str
    slots: np.ndarray
    leading_slot: int

    @property
    def size(self) -> int:
        return len(self.slots)


def _centred(name: str, points: np.ndarray, leading_slot: int) -> Formation:
    points = np.asarray(points, dtype=float)
    slots = points - points.mean(axis=0)
    slots.setflags(write=False)
    return Formation(name, slots, leading_slot)


def _check(n: int, area: float, minimum: int, shape: str) -> None:
    if not isinstance(n, (int, np.integer)) or n < minimum:
        raise InputError(f"a {shape} needs at least {minimum} vehicles, got {n}")
    if not (math.isfinite(area) and area > 0):
        raise InputError(f"formation area must be a positive number, got {area}")


def _along(vertices: np.ndarray, n: int) -> np.ndarray:
    """n points evenly spaced by arc length along the closed polygon, starting at vertex 0."""
    closed = np.vstack([vertices, vertices[:1]])
    edges = np.diff(closed, axis=0)
    lengths = np.hypot(edges[:, 0], edges[:, 1])
    ends = np.cumsum(lengths)
    s = np.arange(n) * ends[-1] / n
    edge = np.searchsorted(ends, s, side="right")
    start = ends[edge] - lengths[edge]
    t = (s - start) / lengths[edge]
    return closed[edge] + t[:, None] * edges[edge]


def closest(points: np.ndarray) -> float:
    """The smallest distance between two of the points (inf for fewer than two)."""
    if len(points) < 2:
        return math.inf
    distance, _ = cKDTree(points).query(points, k=2)
    return float(distance[:, 1].min())


def _allot(total: int, capacity: np.ndarray, least: int) -> np.ndarray:
    """total split into counts from `least` to `capacity` each (capacity sums to total at least),
    in proportion to what each can take beyond `least`."""
    room = capacity - least
    extra = total - least * len(capacity)
    ideal = extra * room / room.sum()
    counts = np.minimum(np.floor(ideal).astype(int), room)
    spare = np.where(counts < room, ideal - counts, -np.inf)
    counts[np.argsort(-spare, kind="stable")[: extra - counts.sum()]] += 1
    return least + counts


def _edge_lengths(vertices: np.ndarray) -> np.ndarray:
    edges = np.roll(vertices, -1, axis=0) - vertices
    return np.hypot(edges[:, 0], edges[:, 1])


def _on_edges(vertices: np.ndarray, n: int) -> np.ndarray:
    """n points on the closed polygon, enlarged about the origin if it is too short for them: its
    vertices, from vertex 0, and the rest evenly along each edge, in proportion to how many gaps
    of MIN_SPACING it holds. They are MIN_SPACING apart at least if no angle is under 60 degrees
    (the square, the equilateral triangle)."""
    lengths = _edge_lengths(vertices)
    gaps = np.floor(lengths / MIN_SPACING).astype(int)
    if gaps.sum() < n or gaps.min() < 1:
        # Each edge then loses less than a gap to the floor: n gaps in all, one on each at least.
        scale = (n + len(vertices)) * MIN_SPACING / lengths.sum()
        vertices = vertices * max(scale, MIN_SPACING / lengths.min())
        gaps = np.floor(_edge_lengths(vertices) / MIN_SPACING).astype(int)
    gaps = _allot(n, gaps, 1)
    ends = np.roll(vertices, -1, axis=0)
    return np.vstack(
        [
            a + (b - a) * np.arange(g)[:, None] / g
            for a, b, g in zip(vertices, ends, gaps, strict=True)
        ]
    )


def _on_circle(radius: float, n: int) -> np.ndarray:
    angle = 2 * math.pi * np.arange(n) / n
    return radius * np.column_stack([np.cos(angle), np.sin(angle)])


def _flyable(own: np.ndarray, spread: Callable[[], np.ndarray]) -> np.ndarray:
    """The shape's own slots if they are MIN_SPACING apart, else spread ones."""
    return own if closest(own) >= MIN_SPACING else spread()


def square(n: int, area: float) -> Formation:
    """n slots evenly along the perimeter of a square of side sqrt(area), from the front corner
    (closer than MIN_SPACING: spread, `_on_edges`)."""
    _check(n, area, 4, "square")
    h = math.sqrt(area) / 2
    corners = np.array([[h, h], [h, -h], [-h, -h], [-h, h]])
    points = _flyable(_along(corners, n), lambda: _on_edges(corners, n))
    return _centred("square", points, 0)


def circle(n: int, area: float) -> Formation:
    """n slots evenly on a circle of radius sqrt(area/pi) (paper section VII.B); closer than
    MIN_SPACING, on a circle wide enough for them."""
    _check(n, area, 2, "circle")
    radius = math.sqrt(area / math.pi)
    wider = MIN_SPACING / (2 * math.sin(math.pi / n))  # chords of MIN_SPACING
    own = _on_circle(radius, n)
    return _centred("circle", _flyable(own, lambda: _on_circle(max(radius, wider), n)), 0)


def triangle_split(n: int, side: float, base: float) -> tuple[int, int]:
    """x slots on each equal side and y on the base, 3 + 2x + y = n, spacing as even as can be."""
    candidates = [(x, n - 3 - 2 * x) for x in range((n - 3) // 2 + 1)]
    return min(candidates, key=lambda xy: abs(side / (xy[0] + 1) - base / (xy[1] + 1)))


def triangle(n: int, area: float, aspect: float = math.sqrt(3)) -> Formation:
    """The paper's isosceles triangle (section VII.A): apex A forward, AD = a, BC = 2b, a*b = area
    (closer than MIN_SPACING: spread, `_on_edges`).

    `aspect` is a/b; the default sqrt(3) makes it equilateral. The vertices sit so that the
    triangle's centroid is the origin (AO = 2 OD) before the slots are re-centred.
    """
    _check(n, area, 3, "triangle")
    if not (math.isfinite(aspect) and aspect > 0):
        raise InputError(f"triangle aspect must be positive, got {aspect}")
    b = math.sqrt(area / aspect)
    a = aspect * b
    apex, left, right = np.array([[2 * a / 3, 0.0], [-a / 3, -b], [-a / 3, b]])
    x, y = triangle_split(n, math.hypot(a, b), 2 * b)
    side_a = np.linspace(apex, left, x + 2)[:-1]
    base = np.linspace(left, right, y + 2)[:-1]
    side_b = np.linspace(right, apex, x + 2)[:-1]
    vertices = np.array([apex, left, right])
    points = _flyable(np.vstack([side_a, base, side_b]), lambda: _on_edges(vertices, n))
    return _centred("triangle", points, 0)


def line(n: int, area: float) -> Formation:
    """n slots abreast on a line across the front, spaced sqrt(area / n) (a cell of area/n each)."""
    _check(n, area, 2, "line")
    spacing = math.sqrt(area / n)
    points = np.column_stack([np.zeros(n), spacing * np.arange(n)])
    return _centred("line", points, 0)


def grid(n: int, area: float) -> Formation:
    """n slots row by row on a near-square grid spaced sqrt(area / n), from a front corner."""
    _check(n, area, 2, "grid")
    cols = math.ceil(math.sqrt(n))
    spacing = math.sqrt(area / n)
    row, col = np.divmod(np.arange(n), cols)
    points = spacing * np.column_stack([-row, col]).astype(float)
    return _centred("grid", points, 0)


SHAPES = {"square": square, "triangle": triangle, "circle": circle, "line": line, "grid": grid}


def from_points(name: str, points: object, leading_slot: int = 0) -> Formation:
    """A formation from given slot positions, re-centred; they must be finite and distinct."""
    try:
        array = np.asarray(points, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: slots must be numbers ({exc})") from None
    if array.ndim != 2 or array.shape[1] != 2 or len(array) < 2:
        raise InputError(f"{name}: need at least 2 slots of two coordinates x,y")
    if not np.isfinite(array).all():
        raise InputError(f"{name}: slot coordinates must be finite")
    if len(np.unique(array, axis=0)) != len(array):
        raise InputError(f"{name}: two slots are at the same position")
    if not 0 <= leading_slot < len(array):
        raise InputError(f"{name}: leading slot {leading_slot} is not a slot index")
    return _centred(name, array, int(leading_slot))


def load(path: str | Path) -> Formation:
    """Slots from a JSON or CSV file (see `gcs.planning.pointfile.read_points`), re-centred."""
    points, leading = read_points(path)
    return from_points(Path(path).name, points, leading or 0)


def make(shape: str, n: int, area: float) -> Formation:
    """A named shape with n slots of the given area, or slots from a file (then n must match)."""
    if shape in SHAPES:
        return SHAPES[shape](n, area)
    if not Path(shape).suffix and not Path(shape).exists():
        raise InputError(f"unknown shape {shape!r}: one of {', '.join(SHAPES)}, or a slots file")
    formation = load(shape)
    if formation.size != n:
        raise InputError(
            f"formation file {shape} has {formation.size} slots but there are {n} vehicles"
        )
    return formation


class Tree(StrEnum):
    """Which slot each slot follows in leader mode (`reference_tree`)."""

    STAR = "star"
    PAPER = "paper"


TREES = tuple(Tree)


def reference_tree(formation: Formation, tree: Tree = Tree.STAR) -> np.ndarray:
    """The reference slot of every slot for leader mode (-1 for the leading slot).

    star: every slot follows the leading slot, a tree of depth 1 (the measurements behind it are in
    docs/follower-rule.md, "Reference trees"). paper: each slot follows the nearest slot that is
    strictly closer to the leading slot (the paper's "another one in the nearby position",
    section VIII.A), acyclic since every path strictly decreases that distance; along a
    perimeter it is a chain about n/2 deep.
    """
    tree = check_tree(tree)
    lead = formation.leading_slot
    if tree == Tree.STAR:
        parent = np.full(formation.size, lead)
    else:
        parent = _nearest_closer(formation.slots, lead)
    parent[lead] = -1
    return parent


def check_tree(tree: object) -> Tree:
    """The tree named, or an InputError naming the choices."""
    try:
        return Tree(tree)
    except ValueError:
        raise InputError(f"tree must be one of {', '.join(TREES)}, got {tree!r}") from None


def _nearest_closer(slots: np.ndarray, lead: int) -> np.ndarray:
    to_leader = np.linalg.norm(slots - slots[lead], axis=1)
    between = np.linalg.norm(slots[:, None, :] - slots[None, :, :], axis=2)
    tolerance = 1e-9 * max(1.0, float(to_leader.max()))
    closer = to_leader[None, :] < to_leader[:, None] - tolerance
    return np.argmin(np.where(closer, between, np.inf), axis=1)


def tree_depths(parent: np.ndarray) -> np.ndarray:
    """How many hops each slot is from the root of a reference tree."""
    depth = np.zeros(len(parent), dtype=int)
    node = np.asarray(parent)
    while (node >= 0).any():
        depth += node >= 0
        node = np.where(node >= 0, parent[np.maximum(node, 0)], -1)
    return depth
