import json
import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from gcs.planning import formations
from protocol.errors import InputError
from vehicle_sim import paper

AREA = paper.AREA
MINIMUM = {"square": 4, "triangle": 3, "circle": 2, "line": 2, "grid": 2}


@pytest.mark.parametrize("shape", list(formations.SHAPES))
def test_every_shape_is_centred_with_n_distinct_slots(shape):
    for n in range(MINIMUM[shape], 60):
        formation = formations.SHAPES[shape](n, AREA)
        assert formation.slots.shape == (n, 2)
        assert np.abs(formation.slots.sum(axis=0)).max() < 1e-9
        assert len(np.unique(formation.slots.round(9), axis=0)) == n
        assert 0 <= formation.leading_slot < n


def rooted_paths(parent: np.ndarray, lead: int) -> None:
    """Every slot's path of references reaches the leading slot without a cycle."""
    assert parent[lead] == -1
    assert (np.delete(parent, lead) >= 0).all()
    for slot in range(len(parent)):
        seen = set()
        while slot != lead:
            assert slot not in seen
            seen.add(slot)
            slot = parent[slot]


@pytest.mark.parametrize("shape", list(formations.SHAPES))
def test_the_star_has_depth_one_and_every_hop_ends_at_the_leading_slot(shape):
    for n in [*range(MINIMUM[shape], 40), 100, 250, 400]:
        formation = formations.SHAPES[shape](n, paper.area_for(n))
        parent = formations.reference_tree(formation)
        lead = formation.leading_slot
        rooted_paths(parent, lead)
        assert formations.tree_depths(parent).max() == 1
        assert (np.delete(parent, lead) == lead).all()


@pytest.mark.parametrize("shape", list(formations.SHAPES))
def test_the_papers_tree_hops_to_the_nearest_closer_slot(shape):
    for n in [*range(MINIMUM[shape], 40), 100, 250, 400]:
        formation = formations.SHAPES[shape](n, paper.area_for(n))
        parent = formations.reference_tree(formation, formations.Tree.PAPER)
        lead = formation.leading_slot
        rooted_paths(parent, lead)
        slots = formation.slots
        to_leader = np.linalg.norm(slots - slots[lead], axis=1)
        for slot in np.delete(np.arange(n), lead):
            closer = to_leader < to_leader[slot] - 1e-6
            nearest = np.linalg.norm(slots[closer] - slots[slot], axis=1).min()
            assert to_leader[parent[slot]] < to_leader[slot]
            assert np.linalg.norm(slots[parent[slot]] - slots[slot]) == pytest.approx(nearest)


@pytest.mark.parametrize("n", [15, 16, 100, 201, 500])
def test_the_papers_tree_on_the_square_is_a_chain_half_the_perimeter_deep(n):
    """Why it does not converge at scale (docs/follower-rule.md, "Reference trees")."""
    formation = formations.square(n, paper.area_for(n))
    parent = formations.reference_tree(formation, "paper")
    assert formations.tree_depths(parent).max() == n // 2


def test_tree_depths_counts_the_hops_to_the_root():
    parent = np.array([-1, 0, 1, 1, 3, 0])
    assert formations.tree_depths(parent).tolist() == [0, 1, 2, 2, 3, 1]


def test_an_unknown_tree_is_refused():
    formation = formations.square(8, AREA)
    with pytest.raises(InputError, match="tree must be one of star, paper, got 'chain'"):
        formations.reference_tree(formation, "chain")


def test_reference_is_the_nearest_closer_slot():
    formation = formations.square(16, AREA)
    parent = formations.reference_tree(formation, formations.Tree.PAPER)
    side = math.sqrt(AREA)
    spacing = side / 4
    for slot in range(1, 16):
        gap = np.linalg.norm(formation.slots[slot] - formation.slots[parent[slot]])
        assert gap == pytest.approx(spacing)


DENSE = [*range(2, 40), 100, 200, 250, 257, 258, 300, 327, 500, 750, 999, 1000]


@pytest.mark.parametrize("shape", list(formations.SHAPES))
def test_at_the_papers_density_slots_are_the_minimum_spacing_apart_up_to_1000(shape):
    for n in [n for n in DENSE if n >= MINIMUM[shape]]:
        formation = formations.SHAPES[shape](n, paper.area_for(n))
        assert formation.slots.shape == (n, 2)
        assert formations.closest(formation.slots) >= formations.MIN_SPACING * (1 - 1e-12)
        assert np.abs(formation.slots.sum(axis=0)).max() < 1e-6
        front = formation.slots[formation.leading_slot, 0]
        assert front == pytest.approx(formation.slots[:, 0].max())


def test_a_shape_whose_slots_are_far_enough_apart_keeps_its_own_layout():
    n = 250  # 9.82 m apart on the circle of the paper's density
    radii = np.linalg.norm(formations.circle(n, paper.area_for(n)).slots, axis=1)
    assert radii == pytest.approx(np.full(n, math.sqrt(paper.area_for(n) / math.pi)))
    square = formations.square(16, AREA)
    assert formations.closest(square.slots) == pytest.approx(math.sqrt(AREA) / 4)


def test_the_circle_of_1000_is_widened_until_its_slots_are_the_minimum_apart():
    """At the paper's density its slots would be 4.91 m apart, under the safety distance."""
    n = 1000
    slots = formations.circle(n, paper.area_for(n)).slots
    radius = formations.MIN_SPACING / (2 * math.sin(math.pi / n))
    assert np.linalg.norm(slots, axis=1) == pytest.approx(np.full(n, radius))
    assert formations.closest(slots) == pytest.approx(formations.MIN_SPACING)
    assert radius > math.sqrt(paper.area_for(n) / math.pi)


@pytest.mark.parametrize(("shape", "corners"), [("square", 4), ("triangle", 3)])
def test_a_polygon_too_short_for_its_slots_is_enlarged_with_a_slot_at_every_corner(shape, corners):
    n = 1000
    formation = formations.SHAPES[shape](n, paper.area_for(n))
    own = formations.SHAPES[shape](15, paper.AREA).slots
    hull = ConvexHull(formation.slots)
    assert len(hull.vertices) == corners
    assert hull.volume > paper.area_for(n)  # the area of a 2-d hull
    widest = np.ptp(formation.slots, axis=0)
    assert widest / widest[0] == pytest.approx(np.ptp(own, axis=0) / np.ptp(own, axis=0)[0])


def test_circle_radius_and_spacing():
    formation = formations.circle(15, AREA)
    radii = np.linalg.norm(formation.slots, axis=1)
    assert radii == pytest.approx(np.full(15, math.sqrt(AREA / math.pi)))


def test_square_has_its_corners_when_n_is_a_multiple_of_four():
    formation = formations.square(16, AREA)
    half = math.sqrt(AREA) / 2
    corners = {(half, half), (half, -half), (-half, -half), (-half, half)}
    slots = {tuple(p) for p in formation.slots.round(9)}
    assert {tuple(np.round(c, 9)) for c in corners} <= slots
    assert tuple(formation.slots[formation.leading_slot].round(9)) == (
        round(half, 9),
        round(half, 9),
    )


def test_square_slots_lie_on_the_perimeter():
    formation = formations.square(15, AREA)
    half = math.sqrt(AREA) / 2
    # Undo the re-centring: slot 0 is the corner (half, half) of the nominal square.
    perimeter = formation.slots - formation.slots[0] + np.array([half, half])
    assert np.isclose(np.abs(perimeter).max(axis=1), half).all()


def test_triangle_layout_follows_the_paper():
    n = 15
    formation = formations.triangle(n, AREA)
    x, y = formations.triangle_split(n, math.hypot(math.sqrt(3), 1), 2.0)
    assert 3 + 2 * x + y == n
    apex = formation.slots[formation.leading_slot]
    assert apex[1] == pytest.approx(0.0, abs=1e-9)
    assert apex[0] == formation.slots[:, 0].max()
    # Equilateral by default: the three vertices are equally far apart.
    hull = formation.slots[[0, x + 1, x + y + 2]]
    sides = [np.linalg.norm(hull[i] - hull[(i + 1) % 3]) for i in range(3)]
    assert sides == pytest.approx([sides[0]] * 3)
    assert 0.5 * sides[0] ** 2 * math.sin(math.pi / 3) == pytest.approx(AREA)


def test_triangle_split_spaces_slots_evenly():
    for n in range(3, 100):
        x, y = formations.triangle_split(n, 200.0, 200.0)
        assert 3 + 2 * x + y == n
        assert abs(x - y) <= 2


@pytest.mark.parametrize(
    ("shape", "n", "area", "message"),
    [
        ("square", 3, AREA, "at least 4"),
        ("triangle", 2, AREA, "at least 3"),
        ("circle", 1, AREA, "at least 2"),
        ("circle", 5, 0.0, "positive"),
        ("circle", 5, float("nan"), "positive"),
    ],
)
def test_bad_shapes_are_refused(shape, n, area, message):
    with pytest.raises(InputError, match=message):
        formations.SHAPES[shape](n, area)


def test_slots_from_json_and_csv(tmp_path):
    points = [[0, 0], [10, 0], [10, 10], [0, 10]]
    json_file = tmp_path / "f.json"
    json_file.write_text(json.dumps({"slots": points, "leading_slot": 2}))
    formation = formations.load(json_file)
    assert formation.leading_slot == 2
    assert formation.slots == pytest.approx(np.array(points) - 5.0)
    csv_file = tmp_path / "f.csv"
    csv_file.write_text("x,y,leading\n0,0,\n10,0,1\n10,10,\n0,10,\n")
    formation = formations.load(csv_file)
    assert formation.leading_slot == 1
    assert formation.slots == pytest.approx(np.array(points) - 5.0)


@pytest.mark.parametrize(
    ("text", "suffix", "message"),
    [
        ("[[0, 0], [0, 0]]", ".json", "same position"),
        ("[[0, 0], [1, nan]]", ".json", "not valid JSON"),
        ('{"slots": [[0, 0], [1, 1]], "leading_slot": 5}', ".json", "leading slot"),
        ("0,0\n1\n", ".csv", "two coordinates"),
        ("0,0\n1,a\n", ".csv", "numbers"),
        ("0,0,1\n1,1,1\n", ".csv", "more than one"),
        ("[[0, 0, 0], [1, 1, 1]]", ".json", "two coordinates"),
    ],
)
def test_bad_slot_files_are_refused(tmp_path, text, suffix, message):
    path = tmp_path / f"f{suffix}"
    path.write_text(text)
    with pytest.raises(InputError, match=message):
        formations.load(path)


def test_make_checks_the_file_size_against_the_vehicles(tmp_path):
    path = tmp_path / "f.json"
    path.write_text("[[0, 0], [1, 0], [0, 1]]")
    assert formations.make(str(path), 3, AREA).size == 3
    with pytest.raises(InputError, match="3 slots but there are 4 vehicles"):
        formations.make(str(path), 4, AREA)
    with pytest.raises(InputError, match="cannot read"):
        formations.make(str(tmp_path / "missing.csv"), 4, AREA)
