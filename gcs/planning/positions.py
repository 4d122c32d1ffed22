"""Start positions read from a file (the random start is `vehicle_sim.paper.random_start`)."""

from __future__ import annotations

import numpy as np

from gcs.planning.pointfile import read_points
from protocol.errors import InputError


def load_positions(path: str) -> np.ndarray:
    """Positions from a JSON or CSV file of x,y rows, checked to be a finite n x 2 array."""
    points, _ = read_points(path)
    try:
        array = np.asarray(points, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{path}: positions must be numbers") from None
    if array.ndim != 2 or array.shape[1] != 2:
        raise InputError(f"{path}: positions must be rows of two coordinates x,y")
    if not np.isfinite(array).all():
        raise InputError(f"{path}: positions must be finite (no NaN or infinity)")
    return array
