from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from protocol.errors import InputError
from vehicle_sim import noise
from vehicle_sim.follower_rule import (
    Neighbours,
    candidate_steps,
    follower_moves,
    holds,
    slot_moves,
    slowed,
)
from vehicle_sim.params import RuleParams
from vehicle_sim.sensing import sense, sense_goals

RULE = RuleParams()
NO_GIVING_WAY = RuleParams(give_way=0.0)


def around(vectors, ids, present=None, arrived=None) -> tuple[np.ndarray, Neighbours]:
    """Sensed vectors to neighbours (m, k, 2) and their Neighbours (positions unused)."""
    vectors = np.asarray(vectors, dtype=float)
    present = np.ones(vectors.shape[:2], bool) if present is None else present
    return vectors, Neighbours(np.asarray(ids), vectors, present, arrived)


NO_NEIGHBOURS = around(np.zeros((1, 0, 2)), np.zeros((1, 0), dtype=int))


def moves_alone(to_goal, params=RULE):
    return follower_moves(np.array([1]), np.array([to_goal], dtype=float), *NO_NEIGHBOURS, params)


def test_inside_the_disc_a_step_is_one_ring_toward_the_goal():
    to_goal = np.array([-100.0, 30.0])
    move, arrived = moves_alone(to_goal)
    assert not arrived[0]
    assert np.linalg.norm(move[0]) == pytest.approx(RULE.ring_width)
    angle = np.arccos(move[0] @ to_goal / np.linalg.norm(move[0]) / np.linalg.norm(to_goal))
    assert angle <= np.pi / RULE.sectors + 1e-12


def test_the_step_brings_the_robot_one_ring_width_closer():
    width = RULE.ring_width
    for distance in np.linspace(2 * width, RULE.radius - 1, 25):
        to_goal = distance * np.array([np.cos(1.0), np.sin(1.0)])
        move, _ = moves_alone(to_goal)
        after = np.linalg.norm(to_goal - move[0])
        # At most half a sector off the radial direction.
        assert (
            distance - width
            <= after
            <= distance - width * np.cos(np.pi / RULE.sectors) + (width**2 / distance)
        )


def test_in_the_innermost_ring_it_stops():
    move, arrived = moves_alone(np.array([0.3 * RULE.ring_width, 0.0]))
    assert arrived[0] and (move == 0).all()


def test_outside_the_disc_it_heads_straight_at_the_goal_at_u_max():
    to_goal = np.array([400.0, -300.0])
    move, arrived = moves_alone(to_goal)
    assert not arrived[0]
    assert move[0] == pytest.approx(RULE.u_max * to_goal / 500.0)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-2000, 2000),
    st.floats(-2000, 2000),
    st.floats(0.1, 50),
    st.integers(2, 400),
    st.integers(3, 64),
)
def test_no_step_is_longer_than_u_max(x, y, u_max, rings, sectors):
    params = RuleParams(u_max=u_max, rings=rings, sectors=sectors)
    steps, _ = candidate_steps(np.array([[x, y]]), params)
    assert (np.linalg.norm(steps, axis=-1) <= u_max * (1 + 1e-12)).all()


def blocked(to_goal, obstacles, own_id=5, other_ids=None, params=RULE):
    """The move of robot own_id with neighbours at the given relative positions."""
    obstacles = np.array([obstacles], dtype=float)
    k = obstacles.shape[1]
    ids = np.array([other_ids if other_ids is not None else [9] * k])
    move, _ = follower_moves(
        np.array([own_id]), np.array([to_goal], dtype=float), *around(obstacles, ids), params
    )
    return move[0]


def test_a_blocked_step_detours_to_the_next_sector_then_the_previous_then_waits():
    to_goal = np.array([0.0, -50.0])
    steps, _ = candidate_steps(np.array([to_goal]), RULE)
    inward, ccw, cw = steps[0]
    assert blocked(to_goal, [inward], params=NO_GIVING_WAY) == pytest.approx(ccw)
    assert blocked(to_goal, [inward, ccw], params=NO_GIVING_WAY) == pytest.approx(cw)
    assert (blocked(to_goal, [inward, ccw, cw], params=NO_GIVING_WAY) == 0).all()


def test_the_higher_id_yields_to_the_lower_id():
    to_goal = np.array([0.0, -50.0])
    steps, _ = candidate_steps(np.array([to_goal]), RULE)
    inward = steps[0, 0]
    # A neighbour just beyond the safety distance of the step: a lower-id robot (right of way,
    # it may move U_max too) blocks, a higher-id one does not.
    obstacle = inward + np.array([RULE.safety + 1.0, 0.0])
    assert blocked(to_goal, [obstacle], own_id=5, other_ids=[3]) != pytest.approx(inward)
    assert blocked(to_goal, [obstacle], own_id=5, other_ids=[8]) == pytest.approx(inward)


def test_padding_neighbours_are_ignored():
    to_goal = np.array([0.0, -50.0])
    steps, _ = candidate_steps(np.array([to_goal]), RULE)
    padding = around(np.array([[steps[0, 0]]]), [[1]], present=np.array([[False]]))
    move, _ = follower_moves(np.array([5]), np.array([to_goal]), *padding, RULE)
    assert move[0] == pytest.approx(steps[0, 0])


def test_exact_sensing_without_noise():
    params = RuleParams(sigma=0.0, bearing_sigma=0.0)
    relative = np.array([[3.0, 4.0], [-10.0, 0.5]])
    z = np.ones(2)
    assert sense(relative, z, z, params) == pytest.approx(relative)


def test_range_noise_is_the_mean_of_n_samples():
    params = RuleParams(sigma=2.0, measurements=16, bearing_sigma=0.0)
    to_goal = np.tile([[30.0, 40.0]], (20000, 1))
    ids = np.arange(1, 20001)
    sensed = sense_goals(ids, to_goal, slot=3, seed=1, params=params)
    distance = np.linalg.norm(sensed, axis=1)
    assert distance.mean() == pytest.approx(50.0, abs=0.02)
    assert distance.std() == pytest.approx(2.0 / 4.0, rel=0.03)
    bearing = np.arctan2(sensed[:, 1], sensed[:, 0])
    assert bearing == pytest.approx(np.arctan2(40.0, 30.0))


def test_noise_is_keyed_not_ordered():
    whole = noise.gaussian(7, np.arange(1, 11)[:, None], np.arange(0, 5)[None, :], 12, 1)
    alone = noise.gaussian(7, 4, 3, 12, 1)
    assert whole[3, 3] == alone
    assert noise.gaussian(7, 4, 3, 13, 1) != alone
    assert noise.gaussian(8, 4, 3, 12, 1) != alone
    assert noise.gaussian(7, 4, 3, 12, 0) != alone


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"rings": 1}, "b must be >= 1"),
        ({"radius": 0.0}, "R"),
        ({"sigma": -0.1}, "sigma"),
        ({"u_max": 0.0}, "U_max"),
        ({"measurements": 0}, "measurements"),
        ({"l0": 300.0}, "l0"),
        ({"sigma": float("nan")}, "finite"),
        ({"give_way": -1.0}, "give way"),
    ],
)
def test_nonsense_parameters_are_refused(change, message):
    with pytest.raises(InputError, match=message):
        RuleParams(**change)


def test_held_robots_stay_put_and_count_as_arrived():
    far = np.array([[0.0, -50.0], [0.0, -50.0]])
    nobody = around(np.zeros((2, 0, 2)), np.zeros((2, 0), dtype=int))
    moves, arrived = follower_moves(
        np.array([1, 2]), far, *nobody, RULE, held=np.array([True, False])
    )
    assert (moves[0] == 0).all() and arrived[0]
    assert np.linalg.norm(moves[1]) > 0 and not arrived[1]


def test_only_the_latching_rule_holds_and_only_fixed_goals():
    arrived = np.array([True, True, False])
    fixed = np.array([True, False, True])
    assert holds(arrived, fixed, RuleParams(latch=True)).tolist() == [True, False, False]
    assert not holds(arrived, fixed, RULE).any()


def test_an_arrived_neighbour_with_the_right_of_way_is_kept_only_the_safety_distance():
    to_goal = np.array([0.0, -50.0])
    steps, _ = candidate_steps(np.array([to_goal]), RULE)
    inward = steps[0, 0]
    obstacle = np.array([[inward + np.array([RULE.safety + 1.0, 0.0])]])
    own = (np.array([5]), np.array([to_goal]))
    moving, _ = follower_moves(*own, *around(obstacle, [[3]], arrived=np.array([[False]])), RULE)
    stopped, _ = follower_moves(*own, *around(obstacle, [[3]], arrived=np.array([[True]])), RULE)
    assert moving[0] != pytest.approx(inward)
    assert stopped[0] == pytest.approx(inward)


def fly(positions, goals, params: RuleParams, slots: int, seed: int = 0):
    """Vehicles 1..n, each knowing all the others as they were relayed (arrived included), for up
    to `slots` slots: the slots until all arrived (None: not by then), and the smallest distance
    between two of them after any slot."""
    positions, goals = np.array(positions, float), np.array(goals, float)
    n = len(positions)
    ids = np.arange(1, n + 1)
    others = np.array([[j for j in range(n) if j != i] for i in range(n)])
    arrived, closest = np.zeros(n, bool), np.inf
    for slot in range(slots):
        known = Neighbours(
            ids[others], positions[others], np.ones(others.shape, bool), arrived[others]
        )
        moves, arrived = slot_moves(
            ids, positions, goals, known, slot=slot, seed=seed, params=params
        )
        positions = positions + moves
        gaps = np.linalg.norm(positions[:, None] - positions[None, :], axis=-1)
        closest = min(closest, gaps[~np.eye(n, dtype=bool)].min())
        if arrived.all():
            return slot + 1, closest
    return None, closest


# Seen in the paper scenario at 250 vehicles (seed 0, square to circle): vehicle 2 waits on the
# goal of vehicle 1, which has the right of way and cannot reach its goal past it.
DEADLOCK = ([[0.0, 0.0], [5.3, 2.5]], [[5.1, 3.6], [9.0, 12.6]])
EXACT = RuleParams(sigma=0.0, bearing_sigma=0.0)


@pytest.mark.parametrize("seed", range(4))
def test_a_vehicle_on_the_goal_of_a_lower_id_waited_for_good_and_now_gives_way(seed):
    for params in (RULE, EXACT):
        before = replace(params, give_way=0.0)  # the rule of before
        assert fly(*DEADLOCK, before, 500, seed)[0] is None
        slots, closest = fly(*DEADLOCK, params, 500, seed)
        assert slots is not None and slots < 20
        assert closest > params.safety - 10 * params.sigma / np.sqrt(params.measurements)


def test_near_a_higher_id_a_step_is_at_most_a_ring_width():
    to_goal = np.array([[400.0, 0.0]])  # outside R_m: a step of U_max
    for other, distance, short in [(2, 9.0, True), (2, 30.0, False), (0, 9.0, False)]:
        vectors, known = around([[[0.0, distance]]], [[other]])
        assert slowed(np.array([1]), np.array([[distance]]), known, RULE)[0] == short
        move, _ = follower_moves(np.array([1]), to_goal, vectors, known, RULE)
        expected = RULE.ring_width if short else RULE.u_max
        assert np.linalg.norm(move[0]) == pytest.approx(expected)
    vectors, known = around([[[0.0, 9.0]]], [[2]])
    move, _ = follower_moves(np.array([1]), to_goal, vectors, known, NO_GIVING_WAY)
    assert np.linalg.norm(move[0]) == pytest.approx(RULE.u_max)


coordinate = st.floats(-25, 25)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.tuples(coordinate, coordinate), min_size=2, max_size=4),
    st.lists(st.tuples(st.floats(-60, 60), st.floats(-60, 60)), min_size=4, max_size=4),
    st.integers(0, 1000),
)
def test_no_pair_ends_a_slot_closer_than_the_safety_distance(positions, goals, slot):
    """Exact sensing, nobody arrived: whoever moves, gives way or passes, pairs at least `safety`
    apart stay so."""
    positions = np.array(positions)
    gaps = np.linalg.norm(positions[:, None] - positions[None, :], axis=-1)
    apart = ~np.eye(len(positions), dtype=bool)
    assume(gaps[apart].min() >= EXACT.safety)
    _, closest = fly(positions, goals[: len(positions)], EXACT, 1, seed=slot)
    assert closest >= EXACT.safety - 1e-6
