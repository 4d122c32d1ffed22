"""Conversion plans: from current positions to a new formation (paper section VII).

A plan is data: phases, each with every robot's goal, its arrangement and its estimated cost.
The batch simulator and the GCS execute it; they may re-plan a phase from the positions the
robots actually reached.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.assignment import Arrangement, assign_center, assign_leader, check_positions
from gcs.errors import FormationError
from gcs.formations import Formation

MODES = ("leader", "center", "leader-center")


@dataclass(frozen=True)
class Phase:
    """One phase: `kind` is "approach" (move together), "leader" or "center"."""

    name: str
    kind: str
    goals: np.ndarray
    estimated_cost: float
    arrangement: Arrangement | None = None
    translation: np.ndarray | None = None


@dataclass(frozen=True)
class Plan:
    formation: Formation
    mode: str
    phases: tuple[Phase, ...]

    @property
    def estimated_cost(self) -> float:
        return float(sum(phase.estimated_cost for phase in self.phases))

    @property
    def arrangement(self) -> Arrangement:
        """The arrangement of the last phase: where the robots end up."""
        return self.phases[-1].arrangement


def approach_threshold(formation: Formation) -> float:
    """Default d0 (eq 66): the formation's radius, the largest slot distance from its center."""
    return float(np.linalg.norm(formation.slots, axis=1).max())


def approach(positions: np.ndarray, center: np.ndarray, d0: float) -> Phase | None:
    """The approach phase (eq 65-67): move together toward center until within d0, or None."""
    offset = center - positions.mean(axis=0)
    distance = float(np.linalg.norm(offset))
    if distance <= d0:
        return None
    translation = offset * (1.0 - d0 / distance)
    goals = positions + translation
    cost = float(len(positions) * translation @ translation)
    return Phase("approach", "approach", goals, cost, translation=translation)


def form_phase(positions: np.ndarray, formation: Formation, kind: str, **target) -> Phase:
    """A forming phase in leader or center mode; target is leader=... or center=...."""
    if kind == "leader":
        arrangement = assign_leader(positions, formation, target.get("leader"))
    else:
        arrangement = assign_center(positions, formation, target.get("center"))
    name = f"{formation.name} ({kind})"
    return Phase(name, kind, arrangement.goals, arrangement.cost, arrangement=arrangement)


def plan_conversion(
    positions,
    formation: Formation,
    mode: str = "center",
    center=None,
    leader: int | None = None,
    d0: float | None = None,
) -> Plan:
    """Plan the conversion to `formation` in one of the paper's four cases (section VII).

    mode "leader": leader by the operator (`leader`) or the system; "center": center by the
    operator (`center`; far away means an approach phase first) or the system (Theorem 2);
    "leader-center": leader mode to get close, then center mode around the reached centroid
    (section III.B's two-phase suggestion).
    """
    positions = check_positions(positions, formation)
    if mode not in MODES:
        raise FormationError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    if mode != "center" and center is not None:
        raise FormationError("a center is given only in center mode")
    if mode == "center" and leader is not None:
        raise FormationError("a leader is given only in leader mode")
    if mode == "leader":
        return Plan(formation, mode, (form_phase(positions, formation, "leader", leader=leader),))
    if mode == "leader-center":
        first = form_phase(positions, formation, "leader", leader=leader)
        second = form_phase(first.goals, formation, "center")
        return Plan(formation, mode, (first, second))
    return _center_plan(positions, formation, center, d0)


def _center_plan(positions: np.ndarray, formation: Formation, center, d0) -> Plan:
    if center is None:
        return Plan(formation, "center", (form_phase(positions, formation, "center"),))
    center = np.asarray(center, dtype=float)
    if center.shape != (2,) or not np.isfinite(center).all():
        raise FormationError("center must be two finite coordinates x,y")
    d0 = approach_threshold(formation) if d0 is None else float(d0)
    if not d0 >= 0:
        raise FormationError(f"approach threshold d0 must be >= 0, got {d0}")
    phases = []
    moved = approach(positions, center, d0)
    if moved is not None:
        phases.append(moved)
        positions = moved.goals
    phases.append(form_phase(positions, formation, "center", center=center))
    return Plan(formation, "center", tuple(phases))
