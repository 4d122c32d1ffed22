"""Stale neighbours: the rule with the ages of the states it steers by, a vehicle that ages what
was relayed to it, and the batch simulator's loss of relayed states (docs/follower-rule.md)."""

import argparse
import math

import numpy as np
import pytest
from harness import from_system

from gcs.evaluation.batch_simulator import (
    Received,
    SlotState,
    lost,
    simulate_conversion,
    step,
    vehicle_ids,
)
from gcs.evaluation.neighbours import neighbours
from gcs.evaluation.report import PhaseTally, SimParams
from gcs.planning import formations
from gcs.planning.modes import Mode
from gcs.planning.orders import goals, on_the_wire, orders_for
from gcs.planning.plan import plan_conversion
from protocol.mavlink import GCS_SYSID, StateFlag, dialect
from protocol.messages import position_target
from vehicle_sim import paper
from vehicle_sim.follower_rule import Neighbours, follower_moves, forgotten, slot_moves
from vehicle_sim.options import add_rule_options, rule_arguments, rule_params
from vehicle_sim.params import RuleParams, sensing_radius
from vehicle_sim.vehicle import Vehicle, VehicleConfig

RULE = RuleParams(give_way=0.0)  # the ages alone (docs/follower-rule.md#giving-way)
U_MAX, SAFETY = RULE.u_max, RULE.safety
AHEAD = np.array([400.0, 0.0])
"""A goal outside R_m: the preferred step is U_max along +x, the detours U_max along -y, +y."""


def move_of(offset, age: int, neighbour_id: int = 9, params: RuleParams = RULE) -> np.ndarray:
    """Robot 5's move toward AHEAD with one neighbour at `offset`, its state `age` slots old
    (sensed exactly: the rule's own vectors)."""
    offset = np.array([[offset]], dtype=float)
    known = Neighbours(
        np.array([[neighbour_id]]), offset, np.ones((1, 1), bool), None, np.array([[age]])
    )
    moves, _ = follower_moves(np.array([5]), AHEAD[None, :], offset, known, params)
    return moves[0]


# -- the rule ------------------------------------------------------------------------------------


def test_an_age_widens_the_margin_by_u_max_a_slot_so_the_vehicle_waits_or_steers_away():
    # 12 m ahead: the step ends 7 m from it. Fresh, that is clear of the safety distance; two
    # slots old it may be 10 m nearer, and every step (7 m, 13 m away) is within 5 + 10 m.
    assert move_of([12.0, 0.0], age=0) == pytest.approx([U_MAX, 0.0])
    assert (move_of([12.0, 0.0], age=2) == 0).all()
    # 20 m ahead, three slots old: straight on ends 15 m away (within 5 + 15), a detour 20.6 m.
    assert move_of([20.0, 0.0], age=0) == pytest.approx([U_MAX, 0.0])
    detour = move_of([20.0, 0.0], age=3)
    assert detour == pytest.approx([0.0, -U_MAX])
    assert math.dist(detour, [20.0, 0.0]) >= SAFETY + 3 * U_MAX


def test_with_every_age_zero_the_rule_is_the_fresh_rule():
    rng = np.random.default_rng(7)
    to_goal = rng.uniform(-400, 400, (50, 2))
    offsets = rng.uniform(-20, 20, (50, 6, 2))
    ids, other = np.arange(1, 51), rng.integers(1, 51, (50, 6))
    fresh = Neighbours(other, offsets, np.ones((50, 6), bool), rng.random((50, 6)) < 0.3)
    aged = Neighbours(fresh.ids, offsets, fresh.present, fresh.arrived, np.zeros((50, 6), int))
    plain = follower_moves(ids, to_goal, offsets, fresh, RULE)
    assert all(
        (a == b).all()
        for a, b in zip(plain, follower_moves(ids, to_goal, offsets, aged, RULE), strict=True)
    )


def test_a_too_stale_neighbour_within_reach_makes_it_wait_one_out_of_reach_does_not():
    strict = RuleParams(stale_slots=1, give_way=0.0)
    # 12 m behind, two slots old: every step away ends 17 m from it, beyond 5 + 10 m, but it
    # could be anywhere within 10 m of where it was: too stale to steer around.
    assert move_of([-12.0, 0.0], age=2) == pytest.approx([U_MAX, 0.0])
    assert (move_of([-12.0, 0.0], age=2, params=strict) == 0).all()
    # 21 m behind: nothing it may do this slot comes within reach.
    assert move_of([-21.0, 0.0], age=2, params=strict) == pytest.approx([U_MAX, 0.0])


def test_a_neighbour_that_may_have_left_the_sensing_range_is_forgotten():
    radius = sensing_radius(RULE)
    at = np.array([[radius - U_MAX - 0.1, 0.0], [radius - U_MAX + 0.1, 0.0], [3.0, 0.0]])
    known = Neighbours(
        np.array([[2, 3, 4]]), at[None], np.ones((1, 3), bool), None, np.array([[1, 1, 1]])
    )
    assert forgotten(np.zeros((1, 2)), known, RULE).tolist() == [[False, True, False]]
    # Silent for long enough, even one that was close may have left: it is forgotten too.
    long_silent = Neighbours(known.ids, at[None], known.present, None, np.array([[0, 0, 7]]))
    assert forgotten(np.zeros((1, 2)), long_silent, RULE).tolist() == [[False, False, True]]


@pytest.mark.parametrize(
    ("age", "moves"), [(RULE.stale_slots, True), (RULE.stale_slots + 1, False)]
)
def test_a_vehicle_whose_reference_is_too_stale_waits_and_has_not_arrived(age, moves):
    no_one = Neighbours(np.zeros((2, 0), int), np.zeros((2, 0, 2)), np.zeros((2, 0), bool))
    positions = np.array([[0.0, 0.0], [50.0, 50.0]])
    goals_ = positions + [[100.0, 0.0], [0.0, 0.0]]  # the second is at its goal
    done, arrived = slot_moves(
        np.array([1, 2]),
        positions,
        goals_,
        no_one,
        slot=0,
        seed=0,
        params=RULE,
        goal_ages=[age, age],
    )
    assert bool(done[0].any()) == moves and arrived.tolist() == [False, moves]


# -- the vehicle ---------------------------------------------------------------------------------


def test_a_vehicle_process_is_given_the_stale_limit_of_its_ground_station():
    parser = argparse.ArgumentParser()
    add_rule_options(parser)
    rule = RuleParams(stale_slots=5)
    assert rule_params(parser.parse_args(rule_arguments(rule))) == rule


def flying(sysid: int = 5, lockstep: bool = False) -> Vehicle:
    """Armed at the origin, flying toward a goal far along +x, no neighbour heard yet."""
    config = VehicleConfig(sysid=sysid, start=(0.0, 0.0), lockstep=lockstep, rule=RULE)
    vehicle = Vehicle(config, 0.0)
    arm = dialect.MAVLink_command_long_message(
        sysid, 1, dialect.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
    )
    for msg in (arm, position_target(sysid, 400.0, 0.0)):
        vehicle.receive(from_system(msg, GCS_SYSID), 0.0)
    return vehicle


def relay(vehicle: Vehicle, sysid: int, x: float, y: float, now: float) -> None:
    """The state of vehicle `sysid` standing at (x, y), relayed to `vehicle` at `now`."""
    state = dialect.MAVLink_formation_state_message(0, 0, x, y, x, y, 0)
    vehicle.receive(from_system(state, sysid), now)


@pytest.mark.parametrize(("periods", "waits"), [(0.5, False), (2.5, True)])
def test_a_neighbour_state_two_slot_periods_old_is_still_avoided(periods, waits):
    vehicle = flying()
    relay(vehicle, 9, 12.0, 0.0, now=0.0)
    state = vehicle.decide(periods * vehicle.slot_period)
    assert bool(state.flags & StateFlag.WAITING) == waits
    assert (state.next_x == state.x) == waits


def test_a_neighbour_that_falls_silent_holds_the_vehicle_only_until_it_may_have_left():
    vehicle = flying()
    relay(vehicle, 1, 8.0, 0.0, now=0.0)  # the right of way, 8 m ahead, then never again
    period, radius = vehicle.slot_period, sensing_radius(RULE)
    states = [vehicle.decide((k + 0.5) * period) for k in range(12)]
    waited = [bool(s.flags & StateFlag.WAITING) for s in states]
    # It waits while the silent one may still be near, then forgets it and flies on.
    longest = math.ceil((radius - 8.0) / U_MAX)
    assert waited == [True] * longest + [False] * (12 - longest)
    assert states[-1].next_x > states[-1].x


def test_in_lockstep_a_state_ages_by_decisions_not_by_time():
    vehicle = flying(lockstep=True)
    relay(vehicle, 9, 12.0, 0.0, now=0.0)
    # Relayed since the last decision: fresh, however long ago (in real time it would wait).
    first = vehicle.decide(2.5 * vehicle.slot_period)
    assert first.next_x > first.x
    # One decision later, not relayed again: it may be 5 m nearer than the 7 m it was, and no
    # step (2 m, 8.6 m from where it was) keeps 5 + 5 m. Fresh, a detour would.
    second = vehicle.decide(2.5 * vehicle.slot_period)
    assert second.flags & StateFlag.WAITING


# -- the batch simulator -------------------------------------------------------------------------


def copies(n: int, row: list[tuple[int, float, int]]) -> Received:
    """Receiver 0 holds (sender, x, slot) states; the other n - 1 receivers hold none."""
    sender = np.full((n, len(row)), n)
    positions, slot = np.zeros((n, len(row), 2)), np.zeros((n, len(row)), int)
    for k, (j, x, t) in enumerate(row):
        sender[0, k], positions[0, k, 0], slot[0, k] = j, x, t
    return Received(sender, positions, np.zeros(sender.shape, bool), slot)


def test_a_lost_state_leaves_the_receiver_its_last_copy_and_the_newest_copy_wins():
    old = copies(3, [(1, 10.0, 4), (2, 20.0, 4), (3, 0.0, 0)])  # sender 3 = n: no state
    merged = old.merged(copies(3, [(2, 25.0, 6), (3, 0.0, 0)]))
    held = zip(merged.sender[0], merged.positions[0, :, 0], merged.slot[0], strict=True)
    assert sorted((int(j), x, int(t)) for j, x, t in held if j < 3) == [(1, 10.0, 4), (2, 25.0, 6)]
    assert (merged.sender[1:] == 3).all()


def test_states_are_lost_at_the_asked_rate_independently_and_the_same_for_the_same_seed():
    sender = np.tile(np.arange(200), (200, 1))
    draws = [lost(sender, slot, 11, 0.3) for slot in range(5)]
    assert np.mean(draws) == pytest.approx(0.3, abs=0.005)
    assert (lost(sender, 3, 11, 0.3) == draws[3]).all()
    assert not (lost(sender, 3, 12, 0.3) == draws[3]).all()
    assert np.corrcoef(draws[0].ravel(), draws[1].ravel())[0, 1] == pytest.approx(0.0, abs=0.02)
    assert not lost(sender, 0, 11, 0.0).any()


SQUARE = formations.square(paper.VEHICLES, paper.AREA)


def test_without_loss_it_flies_as_if_every_vehicle_knew_its_neighbours_current_states():
    # The oracle: each slot, every vehicle steers by the exact current states of the vehicles
    # within the sensing range and of its reference, as the simulator did before states aged.
    start = paper.random_start(paper.VEHICLES, 6)
    phase = plan_conversion(on_the_wire(start), SQUARE, Mode.LEADER).phases[0]
    orders = orders_for(phase, SQUARE, on_the_wire(start))
    state = SlotState(start.copy(), PhaseTally.start(len(start)))
    positions, arrived, ids = start.copy(), np.zeros(len(start), bool), vehicle_ids(len(start))
    for slot in range(60):
        relayed = on_the_wire(positions)
        index, present = neighbours(relayed, sensing_radius(RULE))
        known = Neighbours(ids[index], relayed[index], present, arrived[index])
        moves, arrived = slot_moves(
            ids, positions, goals(orders, relayed), known, slot=slot, seed=6, params=RULE
        )
        positions = positions + moves
        step(state, orders, slot, 6, SimParams())
        assert (state.positions == positions).all(), slot


def paper_square(loss: float, seed: int):
    params = SimParams(state_loss=loss)
    start = paper.random_start(paper.VEHICLES, seed)
    return simulate_conversion(start, SQUARE, Mode.LEADER, params=params, seed=seed)[0]


def test_the_same_seed_loses_the_same_states_and_another_seed_others():
    a, b, c = paper_square(0.3, 2), paper_square(0.3, 2), paper_square(0.3, 3)
    assert (a.trajectory == b.trajectory).all() and a.report == b.report
    assert not np.array_equal(a.trajectory[-1], c.trajectory[-1])
    assert not np.array_equal(a.trajectory, paper_square(0.0, 2).trajectory)


@pytest.mark.parametrize("seed", range(4))
def test_with_30_percent_loss_the_square_with_a_leader_is_reached_without_collision(seed):
    report = paper_square(0.3, seed).report
    assert report.reached and report.collisions == 0, report
    assert report.min_separation >= SimParams().collision_distance
