import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.errors import FormationError
from vehicle_sim import noise
from vehicle_sim.follower_rule import Neighbours, candidate_steps, follower_moves, holds
from vehicle_sim.params import RuleParams
from vehicle_sim.sensing import sense, sense_goals

RULE = RuleParams()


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


def blocked(to_goal, obstacles, own_id=5, other_ids=None):
    """The move of robot own_id with neighbours at the given relative positions."""
    obstacles = np.array([obstacles], dtype=float)
    k = obstacles.shape[1]
    ids = np.array([other_ids if other_ids is not None else [9] * k])
    move, _ = follower_moves(
        np.array([own_id]), np.array([to_goal], dtype=float), *around(obstacles, ids), RULE
    )
    return move[0]


def test_a_blocked_step_detours_to_the_next_sector_then_the_previous_then_waits():
    to_goal = np.array([0.0, -50.0])
    steps, _ = candidate_steps(np.array([to_goal]), RULE)
    inward, ccw, cw = steps[0]
    assert blocked(to_goal, [inward]) == pytest.approx(ccw)
    assert blocked(to_goal, [inward, ccw]) == pytest.approx(cw)
    assert (blocked(to_goal, [inward, ccw, cw]) == 0).all()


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
    ],
)
def test_nonsense_parameters_are_refused(change, message):
    with pytest.raises(FormationError, match=message):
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
