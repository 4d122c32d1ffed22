import numpy as np
import pytest

from gcs import formations
from gcs.assignment import assign_center, assign_leader
from gcs.plan import approach_threshold, plan_conversion
from protocol.errors import FormationError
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
    with pytest.raises(FormationError, match="mode must be"):
        plan_conversion(start, formation, "diagonal")
    with pytest.raises(FormationError, match="only in center mode"):
        plan_conversion(start, formation, "leader", center=(0.0, 0.0))
    with pytest.raises(FormationError, match="only in leader mode"):
        plan_conversion(start, formation, "center", leader=2)
    with pytest.raises(FormationError, match="d0"):
        plan_conversion(start, formation, "center", center=(1e4, 0.0), d0=-1.0)
