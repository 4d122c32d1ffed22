"""The batch simulator: a whole swarm in one process, time slot by time slot.

It executes conversion plans with the follower rule (the same code a vehicle process runs),
re-planning each forming phase from the positions the swarm actually reached.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.formations import Formation
from gcs.modes import Mode
from gcs.neighbours import neighbours, sensing_radius
from gcs.orders import Orders, goals, on_the_wire, orders_for
from gcs.plan import Phase
from gcs.report import PhaseReport, PhaseTally, SimParams
from gcs.scenario import Scenario, Step, phases_of
from vehicle_sim.follower_rule import Neighbours, holds, slot_moves


@dataclass
class PhaseRun:
    """A phase's report, trajectory (slots + 1, n, 2), orders and final goals."""

    phase: Phase
    report: PhaseReport
    trajectory: np.ndarray
    orders: Orders
    final_goals: np.ndarray


@dataclass
class SlotState:
    """What the simulator tracks across the slots of one phase."""

    positions: np.ndarray
    tally: PhaseTally
    held: np.ndarray | None = None
    arrived: np.ndarray | None = None


def vehicle_ids(n: int) -> np.ndarray:
    """The ids the rule and the noise use: MAVLink system ids 1..n."""
    return np.arange(1, n + 1)


def step(state: SlotState, orders: Orders, slot: int, seed: int, params: SimParams) -> bool:
    """Advance the swarm by one slot; returns whether every vehicle was in its innermost ring."""
    positions, rule = state.positions, params.rule
    ids = vehicle_ids(len(positions))
    relayed = on_the_wire(positions)
    index, present = neighbours(relayed, sensing_radius(rule))
    state.tally.observe(positions, index, present, params.collision_distance)
    current_goals = goals(orders, relayed)
    last_arrived = np.zeros(len(ids), bool) if state.arrived is None else state.arrived
    known = Neighbours(ids[index], relayed[index], present, last_arrived[index])
    moves, arrived = slot_moves(
        ids, positions, current_goals, known, slot=slot, seed=seed, params=rule, held=state.held
    )
    state.arrived = arrived
    state.held = holds(arrived, orders.reference < 0, rule)
    state.positions = positions + moves
    state.tally.path_length += np.hypot(moves[:, 0], moves[:, 1])
    return bool(arrived.all())


def run_phase(
    positions: np.ndarray,
    phase: Phase,
    formation: Formation,
    params: SimParams,
    seed: int,
    first_slot: int = 0,
) -> PhaseRun:
    """Run one phase's orders until the formation is reached or max_slots."""
    orders = orders_for(phase, formation, on_the_wire(positions))
    state = SlotState(np.array(positions, dtype=float), PhaseTally.start(len(positions)))
    trajectory = [state.positions]
    calm = 0
    for slot in range(first_slot, first_slot + params.max_slots):
        calm = calm + 1 if step(state, orders, slot, seed, params) else 0
        trajectory.append(state.positions)
        if calm >= params.hold:
            break
    final = state.positions
    final_goals = goals(orders, final)
    report = state.tally.report(
        phase.name,
        phase.estimated_cost,
        final,
        final_goals,
        len(trajectory) - 1,
        calm >= params.hold,
    )
    return PhaseRun(phase, report, np.array(trajectory), orders, final_goals)


def simulate_conversion(
    start,
    formation: Formation,
    mode: Mode = Mode.CENTER,
    center=None,
    leader: int | None = None,
    d0: float | None = None,
    params: SimParams | None = None,
    seed: int = 0,
    first_slot: int = 0,
) -> list[PhaseRun]:
    """Plan a conversion and fly it: an approach phase as planned, every forming phase re-planned
    from the positions reached (as the paper's GCS does once the swarm is near). The GCS plans
    from positions as reported over the link."""
    params = params or SimParams()
    positions = np.asarray(start, dtype=float)
    step_ = Step(formation.name, mode, None if center is None else tuple(center), leader, d0)
    slot, runs = first_slot, []

    def reported() -> np.ndarray:
        """Where the GCS believes the swarm is now (positions as reported over the link)."""
        return on_the_wire(positions)

    for phase in phases_of(step_, formation, reported):
        run = run_phase(positions, phase, formation, params, seed, slot)
        runs.append(run)
        positions, slot = run.trajectory[-1], slot + run.report.slots
    return runs


def simulate_scenario(
    start, scenario: Scenario, params: SimParams | None = None, seed: int = 0
) -> list[PhaseRun]:
    """Fly every step of a scenario in turn, each from where the last one ended."""
    positions, slot, runs = np.asarray(start, dtype=float), 0, []
    for step_ in scenario.steps:
        formation = scenario.formation(step_)
        center = None if step_.center is None else np.array(step_.center)
        new = simulate_conversion(
            positions, formation, step_.mode, center, step_.leader, step_.d0, params, seed, slot
        )
        runs.extend(new)
        positions = new[-1].trajectory[-1]
        slot += sum(run.report.slots for run in new)
    return runs
