import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs.planning import formations
from gcs.planning.assignment import assign_center, assign_fixed, assign_leader, assign_random
from protocol.errors import InputError
from vehicle_sim import paper

AREA = paper.AREA


def brute_center(positions, formation, center):
    best = np.inf
    for perm in itertools.permutations(range(formation.size)):
        goals = center + formation.slots[list(perm)]
        best = min(best, float(((positions - goals) ** 2).sum()))
    return best


def brute_leader(positions, formation, leaders=None):
    """Eq 4 by enumeration: every leader, every permutation that puts it in the leading slot."""
    n, lead = formation.size, formation.leading_slot
    best = (np.inf, None)
    for perm in itertools.permutations(range(n)):
        leader = perm.index(lead)
        if leaders is not None and leader not in leaders:
            continue
        goals = positions[leader] - formation.slots[lead] + formation.slots[list(perm)]
        best = min(best, (float(((positions - goals) ** 2).sum()), leader))
    return best


shapes = st.sampled_from(["square", "triangle", "circle", "grid", "line"])


@st.composite
def instances(draw, max_n=7):
    shape = draw(shapes)
    n = draw(st.integers(4, max_n))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    spread = draw(st.sampled_from([30.0, 300.0, 3000.0]))
    return formations.SHAPES[shape](n, AREA), rng.uniform(0, spread, (n, 2))


def check_arrangement(arrangement, positions):
    n = len(positions)
    assert sorted(arrangement.slots.tolist()) == list(range(n))
    assert arrangement.cost == pytest.approx(float(((positions - arrangement.goals) ** 2).sum()))


@settings(max_examples=60, deadline=None)
@given(instances())
def test_center_mode_matches_brute_force(instance):
    formation, positions = instance
    arrangement = assign_center(positions, formation)
    check_arrangement(arrangement, positions)
    centroid = positions.mean(axis=0)
    assert arrangement.center == pytest.approx(centroid)
    assert arrangement.goals == pytest.approx(centroid + formation.slots[arrangement.slots])
    assert arrangement.cost == pytest.approx(brute_center(positions, formation, centroid))


@settings(max_examples=30, deadline=None)
@given(instances(), st.tuples(st.floats(-500, 500), st.floats(-500, 500)))
def test_center_mode_with_operator_center_matches_brute_force(instance, center):
    formation, positions = instance
    arrangement = assign_center(positions, formation, center)
    check_arrangement(arrangement, positions)
    assert arrangement.cost == pytest.approx(brute_center(positions, formation, np.array(center)))


@settings(max_examples=60, deadline=None)
@given(instances())
def test_leader_mode_system_leader_matches_brute_force(instance):
    formation, positions = instance
    arrangement = assign_leader(positions, formation)
    check_arrangement(arrangement, positions)
    cost, _ = brute_leader(positions, formation)
    assert arrangement.cost == pytest.approx(cost, rel=1e-9)
    assert arrangement.slots[arrangement.leader] == formation.leading_slot
    assert arrangement.goals[arrangement.leader] == pytest.approx(positions[arrangement.leader])


@settings(max_examples=30, deadline=None)
@given(instances(), st.data())
def test_leader_mode_operator_leader_matches_brute_force(instance, data):
    formation, positions = instance
    leader = data.draw(st.integers(0, formation.size - 1))
    arrangement = assign_leader(positions, formation, leader)
    check_arrangement(arrangement, positions)
    assert arrangement.leader == leader
    cost, _ = brute_leader(positions, formation, leaders={leader})
    assert arrangement.cost == pytest.approx(cost, rel=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_eight_robots_against_enumeration(seed):
    rng = np.random.default_rng(seed)
    formation = formations.square(8, AREA)
    positions = rng.uniform(0, 300, (8, 2))
    cost, leader = brute_leader(positions, formation)
    arrangement = assign_leader(positions, formation)
    assert arrangement.cost == pytest.approx(cost, rel=1e-9)
    centroid = positions.mean(axis=0)
    assert assign_center(positions, formation).cost == pytest.approx(
        brute_center(positions, formation, centroid)
    )


def test_every_leader_pass_equals_the_papers_per_candidate_method():
    rng = np.random.default_rng(7)
    for n in (15, 60, 150):
        formation = formations.square(n, paper.area_for(n))
        positions = rng.uniform(0, paper.start_side_for(n), (n, 2))
        per_candidate = min(assign_leader(positions, formation, leader=i).cost for i in range(n))
        assert assign_leader(positions, formation).cost == pytest.approx(per_candidate, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(instances(max_n=12), st.tuples(st.floats(-50, 50), st.floats(-50, 50)))
def test_theorem2_centroid_minimises_the_cost_over_centers(instance, nudge):
    formation, positions = instance
    best = assign_center(positions, formation).cost
    moved = positions.mean(axis=0) + np.array(nudge)
    assert assign_center(positions, formation, moved).cost >= best - 1e-9 * max(best, 1.0)


def test_center_permutation_does_not_depend_on_the_center():
    rng = np.random.default_rng(3)
    formation = formations.circle(40, AREA)
    positions = rng.uniform(0, 300, (40, 2))
    here = assign_center(positions, formation)
    far = assign_center(positions, formation, (5000.0, -3000.0))
    assert (here.slots == far.slots).all()


def test_hungarian_beats_the_baselines_on_average():
    rng = np.random.default_rng(11)
    formation = formations.square(paper.VEHICLES, AREA)
    gains = []
    for trial in range(50):
        positions = rng.uniform(0, paper.START_SIDE, (paper.VEHICLES, 2))
        best = assign_leader(positions, formation).cost
        fixed = assign_fixed(positions, formation, "leader").cost
        shuffled = assign_random(positions, formation, seed=trial, mode="leader").cost
        assert best <= fixed + 1e-9 and best <= shuffled + 1e-9
        gains.append(min(fixed, shuffled) / best)
    assert np.mean(gains) > 1.5


def test_baselines_are_permutations_and_seeded():
    rng = np.random.default_rng(0)
    formation = formations.circle(10, AREA)
    positions = rng.uniform(0, 300, (10, 2))
    fixed = assign_fixed(positions, formation)
    assert fixed.slots.tolist() == list(range(10))
    assert fixed.center == pytest.approx(positions.mean(axis=0))
    a = assign_random(positions, formation, seed=5)
    b = assign_random(positions, formation, seed=5)
    c = assign_random(positions, formation, seed=6)
    assert (a.slots == b.slots).all() and not (a.slots == c.slots).all()
    led = assign_random(positions, formation, seed=5, mode="leader")
    assert led.slots[led.leader] == formation.leading_slot


@pytest.mark.parametrize(
    ("positions", "message"),
    [
        (np.zeros((5, 3)), "n x 2"),
        (np.full((5, 2), np.nan), "finite"),
        (np.zeros((4, 2)), "4 positions but"),
        ([["a", "b"]] * 5, "numbers"),
    ],
)
def test_bad_positions_are_refused(positions, message):
    formation = formations.circle(5, AREA)
    with pytest.raises(InputError, match=message):
        assign_center(positions, formation)
    with pytest.raises(InputError, match=message):
        assign_leader(positions, formation)


def test_bad_leader_and_center_are_refused():
    formation = formations.circle(5, AREA)
    positions = np.random.default_rng(0).uniform(0, 300, (5, 2))
    with pytest.raises(InputError, match="leader must be"):
        assign_leader(positions, formation, leader=5)
    with pytest.raises(InputError, match="center must be"):
        assign_center(positions, formation, center=(np.nan, 0.0))
    with pytest.raises(InputError, match="mode must be"):
        assign_fixed(positions, formation, mode="sideways")
