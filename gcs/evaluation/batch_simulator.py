"""The batch simulator: a whole swarm in one process, time slot by time slot.

It executes conversion plans with the follower rule (the same code a vehicle process runs),
re-planning each forming phase from the positions the swarm actually reached. Each vehicle knows
the others from the states relayed to it, as a vehicle process does; with `state_loss` some are
lost, and it steers by the last copy it received (docs/follower-rule.md#stale-states).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from statistics import NormalDist

import numpy as np

from gcs.evaluation.neighbours import neighbours, sensing_radius
from gcs.evaluation.phase_end import PhaseEnd
from gcs.evaluation.report import PhaseReport, PhaseTally, SimParams
from gcs.planning.formations import Formation, Tree
from gcs.planning.modes import Mode
from gcs.planning.orders import Orders, goals, on_the_wire, orders_for
from gcs.planning.plan import Phase
from gcs.planning.scenario import Scenario, Step, phases_of
from vehicle_sim import noise
from vehicle_sim.follower_rule import Neighbours, forgotten, holds, slot_moves
from vehicle_sim.params import RuleParams

STATE_LOSS = 2
"""The noise component of the state-loss draws (sensing draws components 0 and 1)."""


@dataclass(frozen=True)
class Received:
    """The last state each of n vehicles received from each other one, in k columns (n, k):
    sender (its index; n marks an empty column), its position and arrived flag as relayed, and
    the slot it arrived in."""

    sender: np.ndarray
    positions: np.ndarray
    arrived: np.ndarray
    slot: np.ndarray

    @staticmethod
    def nothing(n: int) -> Received:
        empty = np.zeros((n, 0), int)
        return Received(empty + n, np.zeros((n, 0, 2)), empty.astype(bool), empty)

    def merged(self, new: Received) -> Received:
        """new's states, and this one's from the senders new has none from."""
        n = len(self.sender)
        columns = [
            np.concatenate(pair, axis=1) for pair in zip(new.arrays(), self.arrays(), strict=True)
        ]
        order = np.argsort(columns[0], axis=1, kind="stable")  # new's first for each sender
        sender = np.take_along_axis(columns[0], order, axis=1)
        keep = sender < n
        keep[:, 1:] &= sender[:, 1:] != sender[:, :-1]
        first = np.argsort(~keep, axis=1, kind="stable")[:, : max(1, keep.sum(axis=1).max())]
        order = np.take_along_axis(order, first, axis=1)
        sender, *rest = (_columns(array, order) for array in columns)
        return Received(np.where(np.take_along_axis(keep, first, axis=1), sender, n), *rest)

    def arrays(self) -> tuple[np.ndarray, ...]:
        return self.sender, self.positions, self.arrived, self.slot


@dataclass
class PhaseRun:
    """A phase's report, trajectory (slots + 1, n, 2), orders and final goals, and the states the
    vehicles had received by its end."""

    phase: Phase
    report: PhaseReport
    trajectory: np.ndarray
    orders: Orders
    final_goals: np.ndarray
    received: Received


def _columns(array: np.ndarray, order: np.ndarray) -> np.ndarray:
    """array's columns (axis 1) in order, row by row."""
    return np.take_along_axis(array, order if array.ndim == 2 else order[:, :, None], axis=1)


@dataclass
class SlotState:
    """What the simulator tracks across the slots of one phase (received: None before any
    state has been relayed)."""

    positions: np.ndarray
    tally: PhaseTally
    received: Received | None = None
    held: np.ndarray | None = None
    arrived: np.ndarray | None = None


def vehicle_ids(n: int) -> np.ndarray:
    """The ids the rule and the noise use: MAVLink system ids 1..n."""
    return np.arange(1, n + 1)


def lost(sender: np.ndarray, slot: int, seed: int, loss: float) -> np.ndarray:
    """Which states relayed this slot (n receivers, k senders) are lost: each receiver, sender
    and slot independently with probability `loss`, keyed by the run's seed."""
    if loss == 0:
        return np.zeros(sender.shape, bool)
    ids = vehicle_ids(len(sender))
    draws = noise.gaussian(seed, ids[:, None], ids[sender], slot, STATE_LOSS)
    return draws < NormalDist().inv_cdf(loss)


def relay(
    state: SlotState,
    index: np.ndarray,
    present: np.ndarray,
    reference: np.ndarray,
    slot: int,
    seed: int,
    loss: float,
) -> None:
    """The GCS relays each vehicle's state to its neighbours and its followers; what is not lost
    is received."""
    n = len(state.positions)
    sender = np.concatenate([index, np.maximum(reference, 0)[:, None]], axis=1)
    routed = np.concatenate([present, (reference >= 0)[:, None]], axis=1)
    routed &= ~lost(sender, slot, seed, loss)
    arrived = np.zeros(n, bool) if state.arrived is None else state.arrived
    relayed = on_the_wire(state.positions)[sender]
    new = Received(
        np.where(routed, sender, n), relayed, arrived[sender], np.full(sender.shape, slot)
    )
    before = Received.nothing(n) if state.received is None else state.received
    state.received = before.merged(new)


def recall(
    state: SlotState, reference: np.ndarray, slot: int, rule: RuleParams
) -> tuple[Neighbours, np.ndarray, np.ndarray]:
    """The neighbours each vehicle steers by, and its reference's position and age as it last
    received them; those that may have left its sensing range are forgotten (but the reference's
    state is kept for its goal)."""
    received, n = state.received, len(state.positions)
    ids = vehicle_ids(n)
    ages = slot - received.slot
    every = Neighbours(
        ids[np.minimum(received.sender, n - 1)],
        received.positions,
        received.sender < n,
        received.arrived,
        ages,
    )
    gone = forgotten(state.positions, every, rule)
    of_reference = received.sender == reference[:, None]
    state.received = replace(received, sender=np.where(gone & ~of_reference, n, received.sender))
    rows, column = np.arange(n), of_reference.argmax(axis=1)
    # An absolute goal is always fresh; a reference never heard from is as good as too stale.
    heard = np.where(of_reference.any(axis=1), ages[rows, column], rule.stale_slots + 1)
    goal_ages = np.where(reference < 0, 0, heard)
    return (
        replace(every, present=every.present & ~gone),
        received.positions[rows, column],
        goal_ages,
    )


def step(state: SlotState, orders: Orders, slot: int, seed: int, params: SimParams) -> bool:
    """Advance the swarm by one slot; returns whether every vehicle was in its innermost ring."""
    positions, rule = state.positions, params.rule
    index, present = neighbours(on_the_wire(positions), sensing_radius(rule))
    state.tally.observe(positions, index, present, params.collision_distance)
    relay(state, index, present, orders.reference, slot, seed, params.state_loss)
    known, anchors, goal_ages = recall(state, orders.reference, slot, rule)
    follows = (orders.reference >= 0)[:, None]
    current_goals = np.where(follows, anchors + orders.target, orders.target)
    moves, arrived = slot_moves(
        vehicle_ids(len(positions)),
        positions,
        current_goals,
        known,
        slot=slot,
        seed=seed,
        params=rule,
        held=state.held,
        goal_ages=goal_ages,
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
    received: Received | None = None,
) -> PhaseRun:
    """Run one phase's orders until the formation is reached or max_slots; `received`: the states
    the vehicles hold from before (None: none)."""
    orders = orders_for(phase, formation, on_the_wire(positions))
    tally = PhaseTally.start(len(positions))
    state = SlotState(np.array(positions, dtype=float), tally, received)
    trajectory = [state.positions]
    end = PhaseEnd(phase, params)
    while not end.ended:
        settled = step(state, orders, first_slot + end.slots, seed, params)
        end = end.after(settled, on_the_wire(state.positions))
        trajectory.append(state.positions)
    final = state.positions
    final_goals = goals(orders, final)
    report = state.tally.report(
        phase.name, phase.estimated_cost, final, final_goals, end.slots, end.reached
    )
    return PhaseRun(phase, report, np.array(trajectory), orders, final_goals, state.received)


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
    received: Received | None = None,
    tree: Tree = Tree.STAR,
) -> list[PhaseRun]:
    """Plan a conversion and fly it: an approach phase as planned, every forming phase re-planned
    from the positions reached (as the paper's GCS does once the swarm is near). The GCS plans
    from positions as reported over the link; the vehicles keep what they received across
    phases."""
    params = params or SimParams()
    positions = np.asarray(start, dtype=float)
    step_ = Step(formation.name, mode, None if center is None else tuple(center), leader, d0, tree)
    slot, runs = first_slot, []

    def reported() -> np.ndarray:
        """Where the GCS believes the swarm is now (positions as reported over the link)."""
        return on_the_wire(positions)

    for phase in phases_of(step_, formation, reported):
        run = run_phase(positions, phase, formation, params, seed, slot, received)
        runs.append(run)
        positions, slot, received = run.trajectory[-1], slot + run.report.slots, run.received
    return runs


def simulate_scenario(
    start, scenario: Scenario, params: SimParams | None = None, seed: int = 0
) -> list[PhaseRun]:
    """Fly every conversion of a scenario in turn, each from where the last one ended (its
    operator's commands and waits are the station's)."""
    positions, slot, runs, received = np.asarray(start, dtype=float), 0, [], None
    for step_ in scenario.conversions:
        formation = scenario.formation(step_)
        center = None if step_.center is None else np.array(step_.center)
        new = simulate_conversion(
            positions,
            formation,
            step_.mode,
            center,
            step_.leader,
            step_.d0,
            params,
            seed,
            slot,
            received,
            step_.tree,
        )
        runs.extend(new)
        positions, received = new[-1].trajectory[-1], new[-1].received
        slot += sum(run.report.slots for run in new)
    return runs
