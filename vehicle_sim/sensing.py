"""Noisy range and bearing sensing (paper section V.B, eq 20, 21)."""

from __future__ import annotations

import numpy as np

from vehicle_sim import noise
from vehicle_sim.params import RuleParams


def sense(relative: np.ndarray, z_range: np.ndarray, z_bearing: np.ndarray, params: RuleParams):
    """Estimated relative vectors from true ones (..., 2), given standard normal draws.

    The robot takes n range samples, each N(r, sigma^2), and n bearing samples; it uses their
    means, which are exactly N(r, sigma^2 / n) and N(theta, bearing_sigma^2 / n).
    """
    n = params.measurements
    distance = np.hypot(relative[..., 0], relative[..., 1])
    bearing = np.arctan2(relative[..., 1], relative[..., 0])
    distance = np.abs(distance + params.sigma / np.sqrt(n) * z_range)
    bearing = bearing + params.bearing_sigma / np.sqrt(n) * z_bearing
    return np.stack([distance * np.cos(bearing), distance * np.sin(bearing)], axis=-1)


def sense_goals(ids, to_goal: np.ndarray, slot: int, seed: int, params: RuleParams):
    """Every robot's estimate of the vector to its goal at this slot."""
    z_range = noise.gaussian(seed, ids, noise.GOAL, slot, 0)
    z_bearing = noise.gaussian(seed, ids, noise.GOAL, slot, 1)
    return sense(to_goal, z_range, z_bearing, params)


def sense_neighbours(ids, neighbour_ids, to_neighbour, slot: int, seed: int, params: RuleParams):
    """Estimates of the vectors to neighbours: ids (m,), neighbour_ids (m, k), vectors (m, k, 2)."""
    observer = np.asarray(ids)[:, None]
    z_range = noise.gaussian(seed, observer, neighbour_ids, slot, 0)
    z_bearing = noise.gaussian(seed, observer, neighbour_ids, slot, 1)
    return sense(to_neighbour, z_range, z_bearing, params)
