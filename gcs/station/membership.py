"""Who flies when vehicles are lost or join: the loss policies, the smallest swarm a scenario
allows, and the `hole` policy's orders (pure functions over the phase's arrays)."""

from __future__ import annotations

import dataclasses
from enum import StrEnum

import numpy as np

from gcs.planning import formations
from gcs.planning.modes import PhaseKind
from gcs.planning.orders import Orders, RobotIndex, on_the_wire
from gcs.planning.plan import Phase
from gcs.planning.scenario import Scenario
from protocol.errors import InputError

ADMIT_AFTER_S = 3.0
"""A vehicle that joins or comes back flies after this long of steady frames and a fresh state."""
MAX_ADMIT_BACKOFF = 16
"""A vehicle lost again after it was admitted waits twice as long each time, up to this factor:
a vehicle flapping in and out re-plans the swarm a bounded number of times."""


class LossPolicy(StrEnum):
    """What the station does when a flying vehicle is lost."""

    REPLAN = "replan"
    """The current phase planned again for the vehicles left (the formation rebuilt for n - 1)."""
    HOLE = "hole"
    """The lost vehicle's slot stays empty and the others keep theirs until the phase ends."""
    ABORT = "abort"
    """The run ends."""


LOSS_POLICIES = tuple(LossPolicy)


def minimum_vehicles(scenario: Scenario) -> int:
    """The smallest swarm for which every step's formation can be made (a slots file: its size)."""
    for n in range(2, scenario.vehicles + 1):
        try:
            for step in scenario.conversions:
                formations.make(step.formation, n, step.area or scenario.area)
        except InputError:
            continue
        return n
    return scenario.vehicles


def admit_delay(admit_after_s: float, losses: int) -> float:
    """How long a vehicle lost `losses` times must be heard steadily before it is admitted."""
    return admit_after_s * min(2 ** max(losses - 1, 0), MAX_ADMIT_BACKOFF)


def orders_without(orders: Orders, robot: RobotIndex) -> Orders:
    """The orders with `robot` gone and its slot left empty: its followers follow its reference
    at their offset plus its own; if it was the leader, its first follower leads from the goal it
    had (the lost leader's goal plus its offset), and its other followers follow that one."""
    reference, target = orders.reference.copy(), orders.target.astype(float)
    followers = np.flatnonzero(reference == robot)
    parent = reference[robot]
    if parent >= 0:
        reference[followers] = parent
        target[followers] += target[robot]
    elif len(followers):
        successor, others = followers[0], followers[1:]
        target[others] -= target[successor]
        reference[others] = successor
        target[successor] += target[robot]
        reference[successor] = -1
    keep = np.arange(len(reference)) != robot
    reference = reference[keep]
    reference = np.where(reference > robot, reference - 1, reference)
    return Orders(reference, on_the_wire(target[keep]))


def phase_without(phase: Phase, robot: RobotIndex) -> Phase:
    """The phase with `robot`'s slot left empty (the `hole` policy)."""
    arrangement = phase.arrangement
    if arrangement is not None:
        leader = arrangement.leader
        if leader is not None:
            leader = None if leader == robot else leader - (leader > robot)
        arrangement = dataclasses.replace(
            arrangement,
            slots=np.delete(arrangement.slots, robot),
            goals=np.delete(arrangement.goals, robot, axis=0),
            leader=leader,
        )
    return dataclasses.replace(
        phase, goals=np.delete(phase.goals, robot, axis=0), arrangement=arrangement
    )


def leader_of(phase: Phase, orders: Orders) -> RobotIndex | None:
    """The robot that leads a leader-mode phase (the one that follows no one), else None."""
    if phase.kind != PhaseKind.LEADER:
        return None
    return RobotIndex(int(np.flatnonzero(orders.reference < 0)[0]))
