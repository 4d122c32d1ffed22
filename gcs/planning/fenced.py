"""Plans checked against the geofence before anything flies: every goal inside it, and every
robot's straight path from where the phase starts to its goal (the approach) inside it too.
Pure: fences, positions and phases in, one line naming what is outside (or None) out."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from gcs.planning import formations
from gcs.planning.plan import Phase, Plan, plan_conversion
from gcs.planning.scenario import Scenario, Step
from vehicle_sim.fence import Fence


def phase_problem(fence: Fence, positions: np.ndarray, phase: Phase) -> str | None:
    """Why the phase flown from positions leaves the fence: the slots (or, for an approach,
    the robots) whose goals are outside, and the robots whose paths to their goals leave it."""
    outside = ~fence.inside(phase.goals)
    leaving = [
        i
        for i, (start, goal) in enumerate(zip(positions, phase.goals, strict=True))
        if not outside[i] and fence.leaves(start, goal)
    ]
    if not outside.any() and not leaving:
        return None
    said = []
    if outside.any() and phase.arrangement is None:
        said.append(f"{_named('robot', np.flatnonzero(outside))} would end outside it")
    elif outside.any():
        slots = np.sort(phase.arrangement.slots[outside])
        said.append(f"{_named('slot', slots)} {'are' if len(slots) > 1 else 'is'} outside it")
    if leaving:
        said.append(f"{_named('robot', leaving)} would leave it on the way")
    return f"{phase.name}: {' and '.join(said)}"


def scenario_problem(fence: Fence, starts: np.ndarray, scenario: Scenario) -> str | None:
    """How the scenario flown from starts leaves the fence: starts outside it, or its first
    phase that leaves it, planned as the batch simulator flies it (each phase from the goals of
    the one before)."""
    positions = np.asarray(starts, dtype=float)
    outside = np.flatnonzero(~fence.inside(positions))
    if len(outside):
        return f"{_named('robot', outside)} would start outside it"
    for number, step in enumerate(scenario.steps, 1):
        if not isinstance(step, Step):
            continue
        formation = formations.make(step.formation, len(positions), step.area or scenario.area)
        center = None if step.center is None else np.array(step.center)
        plan = plan_conversion(
            positions, formation, step.mode, center, step.leader, step.d0, step.tree
        )
        problem = plan_problem(fence, positions, plan)
        if problem is not None:
            return f"step {number}, {problem}"
        positions = plan.phases[-1].goals
    return None


def plan_problem(fence: Fence, starts: np.ndarray, plan: Plan) -> str | None:
    """How one conversion's plan flown from starts leaves the fence: its first phase that does."""
    positions = np.asarray(starts, dtype=float)
    for phase in plan.phases:
        problem = phase_problem(fence, positions, phase)
        if problem is not None:
            return problem
        positions = phase.goals
    return None


def _named(what: str, indices: Iterable[int]) -> str:
    """Indices as `formation plan`'s tables number robots and slots (from 0), after what they
    are: "slot 2", "slots 0, 3"."""
    numbers = [str(int(i)) for i in indices]
    return f"{what}{'s' if len(numbers) > 1 else ''} {', '.join(numbers)}"
