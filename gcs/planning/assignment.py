"""Arrangement: which vehicle takes which slot (paper section III, eq 2-7).

Leader mode tries every vehicle as the leader in one assignment solve instead of the paper's n
separate ones; see `assign_leader` for why that is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

from gcs.planning.formations import Formation
from gcs.planning.modes import Mode
from protocol.errors import InputError

MAX_VEHICLES = 10_000
"""The largest swarm planned: the assignment's cost matrix is n x n, and 10,000 vehicles take
about a minute and 2.5 GB on two cores (a circle, `formation plan`); twice as many would take
four times the memory."""


def check_plannable(n: int) -> int:
    """n, or an InputError for a swarm too large to plan (before anything is built for it)."""
    if n > MAX_VEHICLES:
        raise InputError(
            f"--vehicles {n}: the largest swarm planned is {MAX_VEHICLES} vehicles (the "
            "assignment weighs every vehicle against every slot)"
        )
    return n


@dataclass(frozen=True)
class Arrangement:
    """slots[i] is robot i's slot; goals[i] its final position; cost is eq 2 or eq 3 summed."""

    slots: np.ndarray
    cost: float
    goals: np.ndarray
    leader: int | None = None
    center: np.ndarray | None = None


def check_positions(positions: object, formation: Formation) -> np.ndarray:
    """The positions as an n x 2 float array, or an InputError naming what is wrong."""
    try:
        array = np.asarray(positions, dtype=float)
    except (TypeError, ValueError):
        raise InputError("positions must be numbers") from None
    if array.ndim != 2 or array.shape[1] != 2:
        raise InputError(f"positions must be an n x 2 array, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise InputError("positions must be finite (no NaN or infinity)")
    if len(array) != formation.size:
        raise InputError(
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
        raise InputError("center must be two finite coordinates x,y")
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

    With leader=None every robot is tried as the leader and the cheapest kept, in one assignment
    solve. Leader l puts the goals at x_l - f_lead + f_j, so eq 4's cost of l and a permutation
    s is sum_i ||x_i - f_s(i) - t||^2 with t = x_l - f_lead, that is
    sum_i ||x_i - f_s(i)||^2 - 2 t . sum_i (x_i - f_s(i)) + n ||t||^2. With the positions
    centred (the slots are), the middle sum is 0 and ||t||^2 is the base cost of l in the
    leading slot. So the best pair is the best permutation of the base problem (cost
    ||x_i - f_j||^2) with the leading slot's column weighted n + 1; its leader is whoever it
    puts in the leading slot.
    """
    positions = check_positions(positions, formation)
    n, lead = formation.size, formation.leading_slot
    if leader is not None:
        if not isinstance(leader, (int, np.integer)) or not 0 <= leader < n:
            raise InputError(f"leader must be a robot index from 0 to {n - 1}, got {leader}")
        return _assign_given_leader(positions, formation, int(leader))
    cost = squared_distances(positions - positions.mean(axis=0), formation.slots)
    cost[:, lead] *= n + 1
    rows, cols = linear_sum_assignment(cost)
    slots = np.empty(n, dtype=int)
    slots[rows] = cols
    return _leader_arrangement(positions, formation, slots, rows[cols == lead][0])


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
    raise InputError(f"mode must be 'leader' or 'center', got {mode!r}")
