"""Arrangement: which vehicle takes which slot (paper section III, eq 2-7).

Leader mode tries every vehicle as the leader in one O(n^3) pass instead of the paper's n
separate Hungarian solves; see `assign_leader` for why that is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from gcs.formations import Formation
from gcs.modes import Mode
from protocol.errors import FormationError


@dataclass(frozen=True)
class Arrangement:
    """slots[i] is robot i's slot; goals[i] its final position; cost is eq 2 or eq 3 summed."""

    slots: np.ndarray
    cost: float
    goals: np.ndarray
    leader: int | None = None
    center: np.ndarray | None = None


def check_positions(positions: object, formation: Formation) -> np.ndarray:
    """The positions as an n x 2 float array, or a FormationError naming what is wrong."""
    try:
        array = np.asarray(positions, dtype=float)
    except (TypeError, ValueError):
        raise FormationError("positions must be numbers") from None
    if array.ndim != 2 or array.shape[1] != 2:
        raise FormationError(f"positions must be an n x 2 array, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise FormationError("positions must be finite (no NaN or infinity)")
    if len(array) != formation.size:
        raise FormationError(
            f"{len(array)} positions but the {formation.name} formation has {formation.size} slots"
        )
    return array


def squared_distances(points: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Matrix of ||points[i] - targets[j]||^2."""
    diff = points[:, None, :] - targets[None, :, :]
    return np.einsum("ijk,ijk->ij", diff, diff)


def _fixed_center(positions, formation: Formation, slots: np.ndarray, center) -> Arrangement:
    goals = center + formation.slots[slots]
    cost = float(np.sum((positions - goals) ** 2))
    return Arrangement(slots, cost, goals, center=np.asarray(center, dtype=float))


def assign_center(positions, formation: Formation, center=None) -> Arrangement:
    """Center mode (eq 5, eq 7); center=None uses the centroid, optimal by Theorem 2."""
    positions = check_positions(positions, formation)
    if center is None:
        center = positions.mean(axis=0)
    center = np.asarray(center, dtype=float)
    if center.shape != (2,) or not np.isfinite(center).all():
        raise FormationError("center must be two finite coordinates x,y")
    rows, cols = linear_sum_assignment(squared_distances(positions, center + formation.slots))
    slots = np.empty(len(positions), dtype=int)
    slots[rows] = cols
    return _fixed_center(positions, formation, slots, center)


def _leader_arrangement(positions: np.ndarray, formation: Formation, slots: np.ndarray, leader):
    lead = formation.leading_slot
    goals = positions[leader] - formation.slots[lead] + formation.slots[slots]
    cost = float(np.sum((positions - goals) ** 2))
    return Arrangement(slots, cost, goals, leader=int(leader))


def _assign_given_leader(positions: np.ndarray, formation: Formation, leader: int) -> Arrangement:
    n, lead = formation.size, formation.leading_slot
    rows = np.delete(np.arange(n), leader)
    cols = np.delete(np.arange(n), lead)
    # Any translation of either side adds only row and column constants to the squared-distance
    # cost, so the optimal permutation is unchanged; centring both makes the solve fast.
    followers = positions[rows] - positions[rows].mean(axis=0)
    targets = formation.slots[cols] - formation.slots[cols].mean(axis=0)
    r, c = linear_sum_assignment(squared_distances(followers, targets))
    slots = np.empty(n, dtype=int)
    slots[rows[r]] = cols[c]
    slots[leader] = lead
    return _leader_arrangement(positions, formation, slots, leader)


def assign_leader(positions, formation: Formation, leader: int | None = None) -> Arrangement:
    """Leader mode (eq 4, eq 6): the leader takes the leading slot, the others are assigned.

    With leader=None every robot is tried as the leader and the cheapest kept. Translating the
    slots adds only per-row and per-column constants to a squared-distance cost, so every
    candidate's problem is the base problem (cost ||x_i - f_j||^2) with row `leader` and column
    `leading_slot` deleted. Deleting them from the optimal base assignment leaves one row and one
    column unmatched; the best repair is a shortest alternating path between them. All those
    paths start at the leading slot's column, so one single-source shortest-path pass prices all
    n candidates: one assignment solve plus one Bellman-Ford over the columns, O(n^3) in all.
    """
    positions = check_positions(positions, formation)
    n = formation.size
    if leader is not None:
        if not isinstance(leader, (int, np.integer)) or not 0 <= leader < n:
            raise FormationError(f"leader must be a robot index from 0 to {n - 1}, got {leader}")
        return _assign_given_leader(positions, formation, int(leader))
    # Centring the positions changes only row constants, and makes the solve much faster.
    centred = positions - positions.mean(axis=0)
    base = squared_distances(centred, formation.slots)
    rows, cols = linear_sum_assignment(base)
    slot_of = np.empty(n, dtype=int)
    slot_of[rows] = cols
    robot_of = np.argsort(slot_of)
    distance, previous = _alternating_paths(base, robot_of, formation.leading_slot)
    costs = _candidate_costs(centred, formation, base, slot_of, robot_of, distance)
    best = int(np.argmin(costs))
    slots = _repair(slot_of, robot_of, previous, best, formation.leading_slot)
    return _leader_arrangement(positions, formation, slots, best)


def _alternating_paths(base: np.ndarray, robot_of: np.ndarray, source: int):
    """Shortest alternating paths between columns of an optimal assignment (Bellman-Ford,
    relaxing only from the columns whose distance changed in the last round).

    Edge j -> k: the robot holding slot j moves to slot k, changing the cost by
    base[robot_of[j], k] - base[robot_of[k], k]. An optimal assignment has no negative cycle.
    """
    n = len(robot_of)
    weight = base[robot_of, :] - base[robot_of, np.arange(n)][None, :]
    distance = np.full(n, np.inf)
    distance[source] = 0.0
    previous = np.full(n, -1)
    tolerance = 1e-12 * max(1.0, float(np.abs(base).max()))
    changed = np.array([source])
    for _ in range(n):
        through = distance[changed, None] + weight[changed]
        best_from = np.argmin(through, axis=0)
        candidate = through[best_from, np.arange(n)]
        better = candidate < distance - tolerance
        if not better.any():
            break
        distance[better] = candidate[better]
        previous[better] = changed[best_from[better]]
        changed = np.flatnonzero(better)
    return distance, previous


def _candidate_costs(positions, formation, base, slot_of, robot_of, distance) -> np.ndarray:
    """Eq 4's optimum for every leader, from the base optimum and the path distances."""
    lead = formation.leading_slot
    n = len(positions)
    base_total = base[np.arange(n), slot_of].sum()
    without_pair = base_total - base[robot_of[lead], lead]
    # Optimal base cost of the problem without row l and column `lead`, for every l at once.
    reduced = without_pair + distance[slot_of]
    shift = positions - formation.slots[lead]
    sum_positions = positions.sum(axis=0)
    sum_slots = formation.slots.sum(axis=0) - formation.slots[lead]
    # ||x_i - f_j - t||^2 = ||x_i - f_j||^2 - 2 t.x_i + 2 t.f_j + |t|^2 with t = x_l - f_lead.
    return (
        reduced
        - 2 * np.einsum("ij,ij->i", shift, sum_positions[None, :] - positions)
        + 2 * shift @ sum_slots
        + (n - 1) * np.einsum("ij,ij->i", shift, shift)
    )


def _repair(slot_of, robot_of, previous, leader: int, lead: int) -> np.ndarray:
    """The base assignment re-routed along the shortest path from column lead to leader's slot."""
    slots = slot_of.copy()
    column = slot_of[leader]
    while column != lead:
        before = previous[column]
        slots[robot_of[before]] = column
        column = before
    slots[leader] = lead
    return slots


def assign_fixed(positions, formation: Formation, mode: Mode = Mode.CENTER) -> Arrangement:
    """Baseline (section VIII.B): robot i takes slot i."""
    positions = check_positions(positions, formation)
    return _baseline(positions, formation, np.arange(formation.size), mode)


def assign_random(
    positions, formation: Formation, seed: int, mode: Mode = Mode.CENTER
) -> Arrangement:
    """Baseline (section VIII.B): a seeded random permutation."""
    positions = check_positions(positions, formation)
    slots = np.random.default_rng(seed).permutation(formation.size)
    return _baseline(positions, formation, slots, mode)


def _baseline(positions, formation: Formation, slots: np.ndarray, mode: Mode) -> Arrangement:
    """Center mode at the centroid, or leader mode led by the robot in the leading slot."""
    if mode == Mode.CENTER:
        return _fixed_center(positions, formation, slots, positions.mean(axis=0))
    if mode == Mode.LEADER:
        robot = int(np.flatnonzero(slots == formation.leading_slot)[0])
        return _leader_arrangement(positions, formation, slots, robot)
    raise FormationError(f"mode must be 'leader' or 'center', got {mode!r}")
