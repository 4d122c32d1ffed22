"""The follower rule: one time slot of the paper's polar-partition strategy (section IV).

Pure and vectorised over vehicles: the batch simulator calls it for the whole swarm, a vehicle
process for itself (m = 1). What the paper leaves open, decided here (docs/follower-rule.md):

- Regions: n_r rings of width R/n_r and n_theta sectors of 2 pi/n_theta around the goal
  (eq 8-10, with n_r rings so that b = log2 n_r, eq 22). The robot knows only its region.
- Inside R_m, moving from region R_hj to R_(h-1)j is a step between the two regions' centres:
  one ring width toward the goal along the sector's central direction (eq 11). In the innermost
  ring it stops (eq 12). Outside R_m it heads straight at its goal at U_max.
- The detours are the steps to the centres of R_h(j+1), then R_h(j-1) (outside R_m: a step of
  U_max around the goal either way); every step is cut to at most U_max.
- A step is unsafe when it ends within `safety` of a neighbour's sensed position, or within
  `safety + U_max` of a neighbour with a lower id: that one has the right of way and may itself
  move up to U_max. If all three steps are unsafe the robot waits. So a pair never ends a slot
  closer than `safety` (up to sensing error) whoever moves. A neighbour that arrived last slot
  is expected to stay, so only `safety` is kept from it: without that, a robot stopped at its
  goal with the right of way could block another for good. If it does step again (a later
  estimate put it outside its innermost ring) the pair can end min(ring width, U_max) closer.
- With `latch`, a robot whose goal is fixed and that has arrived is held: it stays put.
- Giving way (`give_way`): near a higher id a robot steps at most a ring width, and a robot that
  would wait keeps only `safety` plus a ring width from a lower id that is that near and has not
  arrived; if it would wait even so, it backs off a ring width from the nearest of those. Without
  it, a robot waiting on the goal of a lower id that cannot reach its goal past it, or that
  comes head on, waits for good (docs/follower-rule.md#giving-way).
- A neighbour's state a slots old: it may have moved U_max a since, so the margin to it grows by
  U_max a. Older than `stale_slots`, it is too stale to steer around: the robot waits while it
  could be within reach. A neighbour that may have left the sensing range since (the GCS relays
  only within it) is forgotten. A reference older than `stale_slots`: the robot waits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vehicle_sim.params import RuleParams, sensing_radius
from vehicle_sim.sensing import sense_goals, sense_neighbours


def _rotate(vectors: np.ndarray, angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    x, y = vectors[..., 0], vectors[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def _cap(steps: np.ndarray, u_max: float) -> np.ndarray:
    """Steps longer than U_max shortened to U_max, direction kept."""
    length = np.linalg.norm(steps, axis=-1, keepdims=True)
    return steps * np.minimum(1.0, u_max / np.maximum(length, 1e-300))


def candidate_steps(to_goal: np.ndarray, params: RuleParams) -> tuple[np.ndarray, np.ndarray]:
    """The preferred step and the two detours (m, 3, 2), and whether each robot has arrived."""
    distance = np.hypot(to_goal[:, 0], to_goal[:, 1])
    width, width_angle = params.ring_width, 2 * np.pi / params.sectors
    ring = np.floor(distance / width)
    away = np.arctan2(-to_goal[:, 1], -to_goal[:, 0])  # the robot's bearing seen from the goal
    sector = np.floor(np.mod(away, 2 * np.pi) / width_angle)
    middle = (sector + 0.5) * width_angle
    centre = np.stack([np.cos(middle), np.sin(middle)], axis=-1) * (ring + 0.5)[:, None] * width
    inside = np.stack(
        [
            -centre / (ring + 0.5)[:, None],
            _rotate(centre, width_angle) - centre,
            _rotate(centre, -width_angle) - centre,
        ],
        axis=1,
    )
    heading = to_goal / np.maximum(distance, 1e-300)[:, None]
    outside = params.u_max * np.stack(
        [heading, _rotate(heading, -np.pi / 2), _rotate(heading, np.pi / 2)], axis=1
    )
    steps = np.where((distance < params.radius)[:, None, None], inside, outside)
    return _cap(steps, params.u_max), ring == 0


@dataclass(frozen=True)
class Neighbours:
    """What m vehicles know of their neighbours, k slots each: ids (m, k); positions (m, k, 2);
    present (m, k), False for padding; arrived (m, k), the ones that arrived last slot (None:
    none did); ages (m, k), slots since each state arrived (0: for this decision; None: all 0)."""

    ids: np.ndarray
    positions: np.ndarray
    present: np.ndarray
    arrived: np.ndarray | None = None
    ages: np.ndarray | None = None


def too_stale(ages: np.ndarray, params: RuleParams) -> np.ndarray:
    """States older than `stale_slots`: too old to steer by."""
    return np.asarray(ages) > params.stale_slots


def forgotten(positions: np.ndarray, neighbours: Neighbours, params: RuleParams) -> np.ndarray:
    """(m, k): the neighbours that may be outside the sensing range by now. The GCS relays states
    only within it, so their silence may mean they left, and nothing bounds them any more.

    positions (m, 2): the vehicles' own. A neighbour that left is forgotten at the first state
    that does not come (it was in range then and moved at most U_max a slot), so a swarm that
    loses nothing knows exactly the neighbours it is relayed.
    """
    ages = 0 if neighbours.ages is None else neighbours.ages
    distance = np.linalg.norm(neighbours.positions - positions[:, None, :], axis=-1)
    return neighbours.present & (distance + params.u_max * ages > sensing_radius(params))


def _ages(neighbours: Neighbours) -> np.ndarray | int:
    return 0 if neighbours.ages is None else neighbours.ages


def _right_of_way(ids: np.ndarray, neighbours: Neighbours) -> np.ndarray:
    """(m, k): the neighbours with a lower id that have not arrived: they may move this slot."""
    may_move = neighbours.ids < np.asarray(ids)[:, None]
    return may_move if neighbours.arrived is None else may_move & ~neighbours.arrived


def margins(
    ids: np.ndarray,
    neighbours: Neighbours,
    params: RuleParams,
    passing: np.ndarray | None = None,
) -> np.ndarray:
    """(m, k): how far a step must end from each neighbour's last known position: `safety`, plus
    U_max if it has the right of way and may move this slot (a ring width if it is `passing`:
    slowed), plus U_max per slot of its age."""
    reach = np.where(_right_of_way(ids, neighbours), params.u_max, 0.0)
    if passing is not None:
        reach = np.where(passing, params.ring_width, reach)
    return params.safety + reach + params.u_max * _ages(neighbours)


def slowed(
    ids: np.ndarray, distance: np.ndarray, neighbours: Neighbours, params: RuleParams
) -> np.ndarray:
    """(m,): the robots that step at most a ring width this slot: those that may be within
    `give_way` of a higher id, by their estimate or by its (ten standard deviations of the range
    error apart). distance (m, k): the sensed distances to the neighbours."""
    if params.give_way == 0:
        return np.zeros(len(distance), bool)
    higher = neighbours.present & (neighbours.ids > np.asarray(ids)[:, None])
    reach = params.give_way + 10 * params.sigma / np.sqrt(params.measurements)
    return (higher & (distance - params.u_max * _ages(neighbours) < reach)).any(axis=1)


def passable(
    ids: np.ndarray, distance: np.ndarray, neighbours: Neighbours, params: RuleParams
) -> np.ndarray:
    """(m, k): the lower ids that have not arrived and are within `give_way` wherever they moved
    since their state: they are `slowed` by this robot, so it may pass them closer."""
    near = distance + params.u_max * _ages(neighbours) < params.give_way
    return neighbours.present & _right_of_way(ids, neighbours) & near


def backing_off(
    to_neighbours: np.ndarray, distance: np.ndarray, passing: np.ndarray, params: RuleParams
) -> np.ndarray:
    """(m, 1, 2): a ring width straight away from the nearest of the lower ids a robot passes,
    the step it has left if it would still wait: a robot in the way of a lower id that comes
    head on makes room for it."""
    rows = np.arange(len(distance))
    nearest = np.argmin(np.where(passing, distance, np.inf), axis=1)
    away = -to_neighbours[rows, nearest] / np.maximum(distance[rows, nearest], 1e-300)[:, None]
    return (params.ring_width * away)[:, None, :]


def _unsafe(
    steps: np.ndarray, to_neighbours: np.ndarray, margin: np.ndarray, present: np.ndarray
) -> np.ndarray:
    """(m, s): which of every robot's s steps end within the margin of a neighbour."""
    gap = np.linalg.norm(steps[:, :, None, :] - to_neighbours[:, None, :, :], axis=-1)
    return ((gap < margin[:, None, :]) & present[:, None, :]).any(axis=2)


def follower_moves(
    ids: np.ndarray,
    to_goal: np.ndarray,
    to_neighbours: np.ndarray,
    neighbours: Neighbours,
    params: RuleParams,
    held: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Every robot's move for one slot, and whether it has arrived (innermost ring).

    ids (m,); to_goal (m, 2): sensed vector to the goal; to_neighbours (m, k, 2): sensed vectors
    to the neighbours (their positions are not used); held (m,): robots that stay put and count
    as arrived (see `holds`).
    """
    steps, arrived = candidate_steps(to_goal, params)
    if held is not None:
        arrived = arrived | held
    distance = np.linalg.norm(to_neighbours, axis=-1)
    slow = slowed(ids, distance, neighbours, params)[:, None, None]
    # The preferred step is a ring width up to rounding: it stays as it is.
    steps = np.where(slow, _cap(steps, params.ring_width * (1 + 1e-9)), steps)
    margin = margins(ids, neighbours, params)
    unsafe = _unsafe(steps, to_neighbours, margin, neighbours.present)
    passing = passable(ids, distance, neighbours, params) & unsafe.all(axis=1)[:, None]
    if passing.any():
        margin = margins(ids, neighbours, params, passing)
        steps = np.concatenate([steps, backing_off(to_neighbours, distance, passing, params)], 1)
        unsafe = _unsafe(steps, to_neighbours, margin, neighbours.present)
        unsafe[:, 3] |= ~(passing.any(axis=1) & unsafe[:, :3].all(axis=1))
    choice = np.argmin(unsafe, axis=1)
    safe = ~unsafe[np.arange(len(steps)), choice]
    if neighbours.ages is not None:
        # Too stale to steer around: wait while it may be unsafe from anywhere a step can end.
        reach = np.linalg.norm(to_neighbours, axis=-1) - params.u_max < margin
        stale = neighbours.present & too_stale(neighbours.ages, params)
        safe = safe & ~(stale & reach).any(axis=1)
    moves = steps[np.arange(len(steps)), choice] * (safe & ~arrived)[:, None]
    return moves, arrived


def slot_moves(
    ids: np.ndarray,
    positions: np.ndarray,
    goals: np.ndarray,
    neighbours: Neighbours,
    *,
    slot: int,
    seed: int,
    params: RuleParams,
    held: np.ndarray | None = None,
    goal_ages: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One time slot for m vehicles: sense goal and neighbours with noise, then the rule.

    positions (m, 2): the vehicles' own positions; goals (m, 2): their current goals as they
    know them; neighbours as the vehicles know them (without the forgotten ones); held as in
    `follower_moves`; goal_ages (m,): slots since the state of the reference each goal is taken
    from arrived (None: all fresh). A robot whose reference is too stale waits and has not
    arrived. The batch simulator passes the whole swarm, a vehicle process itself.
    """
    to_goal = goals - positions
    to_neighbours = neighbours.positions - positions[:, None, :]
    sensed_goal = sense_goals(ids, to_goal, slot, seed, params)
    sensed = sense_neighbours(ids, neighbours.ids, to_neighbours, slot, seed, params)
    moves, arrived = follower_moves(ids, sensed_goal, sensed, neighbours, params, held)
    if goal_ages is None:
        return moves, arrived
    usable = ~too_stale(goal_ages, params)
    return moves * usable[:, None], arrived & usable


def holds(arrived: np.ndarray, fixed_goal: np.ndarray, params: RuleParams) -> np.ndarray:
    """Who is held next slot: with `latch`, the robots that arrived and whose goal is fixed."""
    return arrived & fixed_goal if params.latch else np.zeros_like(arrived)
