"""The paper's simulation setting (section VIII.A), the one place its numbers are written.

15 vehicles start uniform in a 300 m x 300 m square (corner at the origin) and form shapes of
area S = 28,800 m² inside an 1100 m x 1100 m arena; the far center of the last conversion is
(-100, 0). Other swarm sizes keep the paper's density: area and start square grow with n, and the
far center and the arena with the start square (the whole scene scaled by sqrt(n / 15) about the
origin).
"""

from __future__ import annotations

import math

import numpy as np

from protocol.errors import InputError
from vehicle_sim.fence import Fence

VEHICLES = 15
AREA = 28800.0
"""S, the area of every formation (m²)."""
AREA_PER_VEHICLE = AREA / VEHICLES
"""The paper's density: 1920 m² of formation per vehicle."""
START_SIDE = 300.0
START_SEPARATION = 10.0
"""Random starts keep vehicles this far apart: real vehicles do not start on top of each other."""
FAR_CENTER = (-100.0, 0.0)
ARENA_LOW = (-400.0, -400.0)
ARENA_HIGH = (700.0, 700.0)
"""The 1100 m x 1100 m arena around the start square, with room for the far center."""


def area_for(n: int) -> float:
    """The formation area of n vehicles at the paper's density."""
    return AREA_PER_VEHICLE * n


def scale_for(n: int) -> float:
    """How much larger than the paper's every length of the scene of n vehicles is."""
    return math.sqrt(n / VEHICLES)


def start_side_for(n: int) -> float:
    """The side of the start square that holds n vehicles at the paper's density."""
    return START_SIDE * scale_for(n)


def far_center_for(n: int) -> tuple[float, float]:
    """The far center of the last conversion, scaled with the start square of n vehicles."""
    return _scaled(FAR_CENTER, n)


def arena_for(n: int) -> tuple[tuple[float, float], tuple[float, float]]:
    """The arena's corners (low, high) around the start square of n vehicles."""
    return _scaled(ARENA_LOW, n), _scaled(ARENA_HIGH, n)


def arena_fence(n: int = VEHICLES) -> Fence:
    """The arena of n vehicles as their fence, when none is given."""
    return Fence.rectangle(*arena_for(n))


def _scaled(point: tuple[float, float], n: int) -> tuple[float, float]:
    k = scale_for(n)
    return (point[0] * k, point[1] * k)


def random_start(
    n: int, seed: int, side: float = START_SIDE, separation: float = START_SEPARATION
) -> np.ndarray:
    """n positions uniform in a side x side square (corner at the origin), no two closer than
    `separation`."""
    rng = np.random.default_rng(seed)
    points = np.empty((0, 2))
    for _ in range(1000 * max(n, 1)):
        if len(points) == n:
            return points
        candidate = rng.uniform(0.0, side, size=2)
        if len(points) == 0 or np.min(np.hypot(*(points - candidate).T)) >= separation:
            points = np.vstack([points, candidate])
    raise InputError(f"cannot place {n} vehicles {separation} m apart in a {side} x {side} area")
