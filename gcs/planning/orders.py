"""Orders: what the GCS tells each vehicle for a phase.

A vehicle either goes to an absolute goal (center mode, approach, the leader itself) or follows a
reference vehicle at an offset (leader mode): its goal is x_ref + f_{d_i} - f_{d_ref}, the sign
the paper means (its p_i = f_{d_h} - f_{d_i} with x_i - x_h = p_i gives the mirror image).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NewType

import numpy as np

from gcs.planning.formations import Formation, reference_tree
from gcs.planning.modes import PhaseKind
from gcs.planning.plan import Phase


def on_the_wire(values) -> np.ndarray:
    """Values as MAVLink carries positions and setpoints: float32, read back as float64.

    The GCS knows positions only as reported, and vehicles know others' positions and their
    orders only as sent, so the batch simulator rounds exactly where the link does.
    """
    return np.asarray(values, dtype=np.float32).astype(np.float64)


RobotIndex = NewType("RobotIndex", int)
"""A robot's index in a plan: its row in the phase's goals and orders (the station flies robot i
as the vehicle members[i])."""


@dataclass(frozen=True)
class Orders:
    """reference[i] is the vehicle robot i follows (-1: none); target[i] its offset from that
    vehicle, or its absolute goal when it follows none."""

    reference: np.ndarray
    target: np.ndarray


def orders_for(phase: Phase, formation: Formation, positions: np.ndarray) -> Orders:
    """The orders that carry out a phase, given the positions at its start."""
    n = len(positions)
    arrangement = phase.arrangement
    if phase.kind != PhaseKind.LEADER:
        return Orders(np.full(n, -1), on_the_wire(phase.goals))
    slot_of = arrangement.slots
    robot_of = np.argsort(slot_of)
    parent_slot = reference_tree(formation, phase.tree)[slot_of]
    reference = np.where(parent_slot >= 0, robot_of[parent_slot], -1)
    offset = formation.slots[slot_of] - formation.slots[np.maximum(parent_slot, 0)]
    target = np.where((reference >= 0)[:, None], offset, positions[arrangement.leader])
    return Orders(reference, on_the_wire(target))


def goals(orders: Orders, positions: np.ndarray) -> np.ndarray:
    """Every vehicle's current goal: its absolute goal, or its reference's position + offset.

    `positions` are the references' positions as the vehicles know them (relayed).
    """
    follows = orders.reference >= 0
    anchor = positions[np.maximum(orders.reference, 0)]
    return np.where(follows[:, None], anchor + orders.target, orders.target)
