import dataclasses
import json

import numpy as np
import pytest

from gcs.evaluation.batch_simulator import simulate_conversion, simulate_scenario
from gcs.planning import formations
from gcs.planning.assignment import assign_center, assign_leader
from gcs.planning.formations import Tree
from gcs.planning.modes import Mode
from gcs.planning.orders import orders_for
from gcs.planning.plan import approach_threshold, approached, plan_conversion
from gcs.planning.scenario import Scenario, Step, load_scenario, phases_of
from protocol.errors import InputError
from vehicle_sim import paper

AREA = paper.AREA


@pytest.fixture
def start():
    return np.random.default_rng(4).uniform(0, 300, (15, 2))


def test_system_center_is_one_phase_at_the_centroid(start):
    formation = formations.circle(15, AREA)
    plan = plan_conversion(start, formation, "center")
    assert [p.kind for p in plan.phases] == ["center"]
    assert plan.arrangement.center == pytest.approx(start.mean(axis=0))
    assert plan.estimated_cost == pytest.approx(assign_center(start, formation).cost)


def test_leader_by_system_and_by_operator(start):
    formation = formations.square(15, AREA)
    chosen = plan_conversion(start, formation, "leader")
    assert chosen.estimated_cost == pytest.approx(assign_leader(start, formation).cost)
    given = plan_conversion(start, formation, "leader", leader=3)
    assert given.arrangement.leader == 3
    assert given.estimated_cost >= chosen.estimated_cost - 1e-9


def test_near_operator_center_needs_no_approach(start):
    formation = formations.circle(15, AREA)
    center = start.mean(axis=0) + [10.0, 0.0]
    plan = plan_conversion(start, formation, "center", center=center)
    assert [p.kind for p in plan.phases] == ["center"]
    assert plan.arrangement.center == pytest.approx(center)


def test_far_operator_center_approaches_first(start):
    formation = formations.circle(15, AREA)
    center = np.array([2000.0, -1000.0])
    plan = plan_conversion(start, formation, "center", center=center, d0=50.0)
    approach, form = plan.phases
    assert approach.kind == "approach" and form.kind == "center"
    moved_centroid = approach.goals.mean(axis=0)
    assert np.linalg.norm(center - moved_centroid) == pytest.approx(50.0)
    # Everyone moves together: the same translation for all.
    assert approach.goals - start == pytest.approx(np.tile(approach.translation, (15, 1)))
    assert form.goals.mean(axis=0) == pytest.approx(center)
    assert form.arrangement.cost == pytest.approx(
        assign_center(approach.goals, formation, center).cost
    )
    assert plan.estimated_cost == pytest.approx(approach.estimated_cost + form.estimated_cost)


def test_an_approach_is_over_once_the_centroid_is_there(start):
    formation = formations.circle(15, AREA)
    plan = plan_conversion(start, formation, "center", center=np.array([2000.0, 0.0]), d0=50.0)
    approach, form = plan.phases
    straggler = approach.goals.copy()
    straggler[0] -= [20.0, 0.0]  # 20 m short: the centroid is 1.33 m short
    assert approached(approach, straggler, tolerance=1.5)
    assert not approached(approach, straggler, tolerance=1.2)
    assert not approached(approach, start, tolerance=1.5)
    assert not approached(form, form.goals, tolerance=1.5)  # a forming phase ends by arrival


def test_default_approach_threshold_is_the_formation_radius():
    formation = formations.circle(15, AREA)
    assert approach_threshold(formation) == pytest.approx(np.sqrt(AREA / np.pi))


def test_leader_then_center(start):
    formation = formations.square(15, AREA)
    plan = plan_conversion(start, formation, "leader-center")
    first, second = plan.phases
    assert first.kind == "leader" and second.kind == "center"
    assert second.goals == pytest.approx(first.goals)


def test_inconsistent_requests_are_refused(start):
    formation = formations.circle(15, AREA)
    with pytest.raises(InputError, match="mode must be"):
        plan_conversion(start, formation, "diagonal")
    with pytest.raises(InputError, match="only in center mode"):
        plan_conversion(start, formation, "leader", center=(0.0, 0.0))
    with pytest.raises(InputError, match="only in leader mode"):
        plan_conversion(start, formation, "center", leader=2)
    with pytest.raises(InputError, match="d0"):
        plan_conversion(start, formation, "center", center=(1e4, 0.0), d0=-1.0)


def test_leader_mode_follows_the_star_unless_the_papers_tree_is_asked_for(start):
    formation = formations.square(15, AREA)
    (star,) = plan_conversion(start, formation, "leader").phases
    (chain,) = plan_conversion(start, formation, "leader", tree="paper").phases
    assert star.tree == Tree.STAR and chain.tree == Tree.PAPER
    assert (star.arrangement.slots == chain.arrangement.slots).all()
    leader, slots = star.arrangement.leader, star.arrangement.slots
    followers = np.delete(np.arange(15), leader)
    orders = orders_for(star, formation, start)
    assert orders.reference[leader] == -1 and (orders.reference[followers] == leader).all()
    offsets = formation.slots[slots] - formation.slots[formation.leading_slot]
    assert orders.target[followers] == pytest.approx(offsets[followers], abs=1e-4)
    parent = formations.reference_tree(formation, Tree.PAPER)
    robot_of = np.argsort(slots)
    orders = orders_for(chain, formation, start)
    assert (orders.reference[followers] == robot_of[parent[slots[followers]]]).all()


def test_the_tree_reaches_every_leader_phase_of_a_step(start):
    formation = formations.square(15, AREA)
    planned = plan_conversion(start, formation, "leader-center", tree="paper").phases[0]
    assert planned.tree == Tree.PAPER
    step = Step("square", Mode.LEADER_CENTER, tree=Tree.PAPER)
    first, second = phases_of(step, formation, lambda: start)
    assert (first.kind, first.tree) == ("leader", Tree.PAPER)
    assert second.kind == "center"


def test_the_batch_simulator_flies_the_tree_of_the_conversion_or_scenario():
    start = paper.random_start(15, 3)
    formation = formations.square(15, AREA)
    (star,) = simulate_conversion(start, formation, Mode.LEADER, seed=3)
    (chain,) = simulate_conversion(start, formation, Mode.LEADER, seed=3, tree=Tree.PAPER)
    leader = star.phase.arrangement.leader
    assert set(np.delete(star.orders.reference, leader)) == {leader}
    assert chain.phase.tree == Tree.PAPER
    assert (np.delete(chain.orders.reference, leader) != leader).any()
    scenario = Scenario("square", 15, AREA, (Step("square", Mode.LEADER, tree=Tree.PAPER),))
    (flown,) = simulate_scenario(start, scenario, seed=3)
    assert flown.phase.tree == Tree.PAPER
    assert (flown.trajectory == chain.trajectory).all()


def test_at_200_vehicles_the_star_forms_the_square_about_as_fast_as_center_mode():
    """The paper's tree does not reach at all here (docs/follower-rule.md, "Reference trees")."""
    n = 200
    start = paper.random_start(n, 0, side=paper.start_side_for(n))
    formation = formations.square(n, paper.area_for(n))
    (center,) = simulate_conversion(start, formation, Mode.CENTER)
    (star,) = simulate_conversion(start, formation, Mode.LEADER)
    assert center.report.reached and star.report.reached and star.report.collisions == 0
    assert star.report.slots <= 2 * center.report.slots
    assert star.report.practical_cost <= 1.1 * star.report.estimated_cost


def test_a_scenario_step_names_its_tree(tmp_path):
    path = tmp_path / "steps.json"
    steps = [{"formation": "square", "mode": "leader", "tree": "paper"}, {"formation": "line"}]
    path.write_text(json.dumps({"steps": steps}))
    first, second = load_scenario(path).steps
    assert first.tree == Tree.PAPER and second.tree == Tree.STAR
    path.write_text(json.dumps({"steps": [{"formation": "square", "tree": "chain"}]}))
    with pytest.raises(InputError, match="steps.json step 1: tree must be one of star, paper"):
        load_scenario(path)


@pytest.mark.parametrize(
    ("steps", "vehicles", "problem"),
    [
        ([{"formation": "circle"}, {"formation": "hexagon"}], 15, "step 2: unknown shape"),
        ([{"formation": "line"}, {"formation": "square"}], 3, "step 2: a square needs at least 4"),
        (
            [{"formation": "line", "mode": "leader", "leader": 15}],
            15,
            "step 1: leader must be a robot",
        ),
        (
            [{"formation": "line", "mode": "leader", "leader": "a"}],
            15,
            "step 1: leader must be a robot",
        ),
    ],
    ids=["unknown-shape", "too-few", "leader-past-the-swarm", "leader-not-an-index"],
)
def test_a_scenario_is_checked_whole_when_loaded(tmp_path, steps, vehicles, problem):
    path = tmp_path / "later.json"
    path.write_text(json.dumps({"vehicles": vehicles, "steps": steps}))
    with pytest.raises(InputError, match=f"^scenario later {problem}"):
        load_scenario(path)


def test_a_scenario_is_checked_again_for_another_swarm_size():
    scenario = Scenario("lines", 4, AREA, (Step("line"), Step("square")))
    assert dataclasses.replace(scenario, vehicles=9).vehicles == 9
    with pytest.raises(InputError, match="^scenario lines step 2: a square needs at least 4"):
        dataclasses.replace(scenario, vehicles=3)


def test_an_unknown_tree_is_refused_by_the_planner(start):
    formation = formations.square(15, AREA)
    with pytest.raises(InputError, match="tree must be one of"):
        plan_conversion(start, formation, "leader", tree="chain")
