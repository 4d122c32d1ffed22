"""Conversion plans: from current positions to a new formation (paper section VII).

A plan is data: phases, each with every robot's goal, its arrangement and its estimated cost.
The batch simulator and the GCS execute it; they may re-plan a phase from the positions the
robots actually reached.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.planning.assignment import Arrangement, assign_center, assign_leader, check_positions
from gcs.planning.formations import Formation, Tree, check_tree
from gcs.planning.modes import MODES, Mode, PhaseKind
from protocol.errors import InputError


@dataclass(frozen=True)
class Phase:
    """tree: who follows whom when the phase is flown in leader mode (`reference_tree`)."""

    name: str
    kind: PhaseKind
    goals: np.ndarray
    estimated_cost: float
    arrangement: Arrangement | None = None
    translation: np.ndarray | None = None
    tree: Tree = Tree.STAR


@dataclass(frozen=True)
class Plan:
    formation: Formation
    mode: Mode
    phases: tuple[Phase, ...]

    @property
    def estimated_cost(self) -> float:
        return float(sum(phase.estimated_cost for phase in self.phases))

    @property
    def arrangement(self) -> Arrangement:
        """The arrangement of the last phase: where the robots end up."""
        return self.phases[-1].arrangement


def approach_threshold(formation: Formation) -> float:
    """Default d0 (eq 67): the formation's radius, the largest slot distance from its center."""
    return float(np.linalg.norm(formation.slots, axis=1).max())


def approach(positions: np.ndarray, center: np.ndarray, d0: float) -> Phase | None:
    """The approach phase (eq 66, 67): move together toward center until within d0, or None."""
    offset = center - positions.mean(axis=0)
    distance = float(np.linalg.norm(offset))
    if distance <= d0:
        return None
    translation = offset * (1.0 - d0 / distance)
    goals = positions + translation
    cost = float(len(positions) * translation @ translation)
    return Phase("approach", PhaseKind.APPROACH, goals, cost, translation=translation)


def approached(phase: Phase, positions: np.ndarray, tolerance: float) -> bool:
    """Whether an approach phase is over (eq 66, 67): the swarm's centroid is within `tolerance`
    of where the phase moves it, however far a straggler still is from its own goal (the forming
    phase after it is planned from where the vehicles are)."""
    if phase.kind != PhaseKind.APPROACH:
        return False
    offset = positions.mean(axis=0) - phase.goals.mean(axis=0)
    return float(np.hypot(*offset)) <= tolerance


def return_phase(positions: np.ndarray, homes: np.ndarray) -> Phase:
    """Every robot back to its home, a fixed goal each (the operator's return): flown by the
    follower rule like any phase, so collision-free; its cost the squared distances."""
    cost = float(np.sum((homes - positions) ** 2))
    return Phase("return home", PhaseKind.RETURN, homes, cost)


def form_phase(
    positions: np.ndarray,
    formation: Formation,
    kind: PhaseKind,
    tree: Tree = Tree.STAR,
    **target,
) -> Phase:
    """A forming phase in leader or center mode; target is leader=... or center=...."""
    if kind == PhaseKind.LEADER:
        arrangement = assign_leader(positions, formation, target.get("leader"))
    else:
        arrangement = assign_center(positions, formation, target.get("center"))
    name = f"{formation.name} ({kind})"
    return Phase(
        name, kind, arrangement.goals, arrangement.cost, arrangement=arrangement, tree=tree
    )


def plan_conversion(
    positions,
    formation: Formation,
    mode: Mode = Mode.CENTER,
    center=None,
    leader: int | None = None,
    d0: float | None = None,
    tree: Tree = Tree.STAR,
) -> Plan:
    """Plan the conversion to `formation` in one of the paper's four cases (section VII).

    mode "leader": leader by the operator (`leader`) or the system; "center": center by the
    operator (`center`; far away means an approach phase first) or the system (Theorem 2);
    "leader-center": leader mode to get close, then center mode around the reached centroid
    (section III.B's two-phase suggestion). `tree`: who follows whom in leader mode.
    """
    positions = check_positions(positions, formation)
    tree = check_tree(tree)
    if mode not in MODES:
        raise InputError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    mode = Mode(mode)
    if mode != Mode.CENTER and center is not None:
        raise InputError("a center is given only in center mode")
    if mode == Mode.CENTER and leader is not None:
        raise InputError("a leader is given only in leader mode")
    if mode == Mode.CENTER:
        return _center_plan(positions, formation, center, d0)
    first = form_phase(positions, formation, PhaseKind.LEADER, tree, leader=leader)
    if mode == Mode.LEADER:
        return Plan(formation, mode, (first,))
    second = form_phase(first.goals, formation, PhaseKind.CENTER)
    return Plan(formation, mode, (first, second))


def _center_plan(positions: np.ndarray, formation: Formation, center, d0) -> Plan:
    if center is None:
        return Plan(formation, Mode.CENTER, (form_phase(positions, formation, PhaseKind.CENTER),))
    center = np.asarray(center, dtype=float)
    if center.shape != (2,) or not np.isfinite(center).all():
        raise InputError("center must be two finite coordinates x,y")
    d0 = approach_threshold(formation) if d0 is None else float(d0)
    if not d0 >= 0:
        raise InputError(f"approach threshold d0 must be >= 0, got {d0}")
    phases = []
    moved = approach(positions, center, d0)
    if moved is not None:
        phases.append(moved)
        positions = moved.goals
    phases.append(form_phase(positions, formation, PhaseKind.CENTER, center=center))
    return Plan(formation, Mode.CENTER, tuple(phases))
