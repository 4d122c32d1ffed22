"""Start positions: the paper's random start (section VIII.A) or a file."""

from __future__ import annotations

import numpy as np

from gcs.errors import FormationError
from gcs.pointfile import read_points

START_SIDE = 300.0
START_SEPARATION = 10.0


def random_start(
    n: int, seed: int, side: float = START_SIDE, separation: float = START_SEPARATION
) -> np.ndarray:
    """n positions uniform in a side x side area (corner at the origin), no two closer than
    `separation`: real vehicles do not start on top of each other."""
    rng = np.random.default_rng(seed)
    points = np.empty((0, 2))
    for _ in range(1000 * max(n, 1)):
        if len(points) == n:
            return points
        candidate = rng.uniform(0.0, side, size=2)
        if len(points) == 0 or np.min(np.hypot(*(points - candidate).T)) >= separation:
            points = np.vstack([points, candidate])
    raise FormationError(
        f"cannot place {n} vehicles {separation} m apart in a {side} x {side} area"
    )


def load_positions(path: str) -> np.ndarray:
    """Positions from a JSON or CSV file of x,y rows, checked to be a finite n x 2 array."""
    points, _ = read_points(path)
    try:
        array = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise FormationError(f"{path}: positions must be numbers") from None
    if array.ndim != 2 or array.shape[1] != 2:
        raise FormationError(f"{path}: positions must be rows of two coordinates x,y")
    if not np.isfinite(array).all():
        raise FormationError(f"{path}: positions must be finite (no NaN or infinity)")
    return array
