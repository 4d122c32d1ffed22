"""Who senses whom: neighbours within reach, from a spatial index (not all pairs)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# The radius is defined with the rule, which forgets a neighbour that may have left it.
from vehicle_sim.params import sensing_radius

__all__ = ["neighbours", "sensing_radius"]


def neighbours(positions: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Indices (m, k) of every robot's neighbours within radius, and a mask of the real entries
    (the robot itself and padding are masked out)."""
    tree = cKDTree(positions)
    k = min(len(positions), 8)
    while True:
        distance, index = tree.query(positions, k=k, distance_upper_bound=radius)
        distance, index = distance.reshape(len(positions), k), index.reshape(len(positions), k)
        if k == len(positions) or np.isinf(distance[:, -1]).all():
            break
        k = min(len(positions), 2 * k)
    own = np.arange(len(positions))[:, None]
    present = np.isfinite(distance) & (index != own)
    return np.where(present, index, own), present
