import json
import subprocess
import sys

import numpy as np
import pytest

from gcs.evaluation.batch_simulator import run_phase, simulate_conversion, simulate_scenario
from gcs.evaluation.report import SimParams
from gcs.planning import formations
from gcs.planning.modes import PhaseKind
from gcs.planning.plan import Phase
from gcs.planning.scenario import PAPER
from protocol.errors import InputError
from vehicle_sim import paper
from vehicle_sim.params import RuleParams

AREA, N = paper.AREA, paper.VEHICLES
SQUARE, CIRCLE = formations.square(N, AREA), formations.circle(N, AREA)


@pytest.mark.parametrize(("formation", "mode"), [(SQUARE, "leader"), (CIRCLE, "center")])
def test_trials_reach_the_formation_without_collisions(formation, mode):
    for seed in range(15):
        (run,) = simulate_conversion(paper.random_start(N, seed), formation, mode, seed=seed)
        report = run.report
        assert report.reached, (seed, report)
        assert report.collisions == 0, (seed, report)
        assert report.min_separation >= SimParams().collision_distance
        # Stopped in the innermost ring, up to the sensing error.
        assert report.formation_bias < 2 * RuleParams().ring_width
        assert report.practical_cost > 0 and report.estimated_cost > 0


def test_the_reached_formation_is_the_planned_one():
    start = paper.random_start(N, 3)
    (run,) = simulate_conversion(start, CIRCLE, "center", seed=3)
    final = run.trajectory[-1]
    centre = run.phase.arrangement.center
    assert np.abs(np.linalg.norm(final - centre, axis=1) - np.sqrt(AREA / np.pi)).max() < 3.0
    assert run.final_goals == pytest.approx(run.phase.goals, abs=1e-4)


def test_leader_mode_followers_keep_the_offset_to_their_reference():
    start = paper.random_start(N, 5)
    (run,) = simulate_conversion(start, SQUARE, "leader", seed=5, tree="paper")
    final = run.trajectory[-1]
    leader = run.phase.arrangement.leader
    assert final[leader] == pytest.approx(start[leader], abs=1e-4)
    follows = run.orders.reference >= 0
    offsets = final[follows] - final[run.orders.reference[follows]]
    assert np.abs(offsets - run.orders.target[follows]).max() < 2 * 2 * RuleParams().ring_width
    # Chasing moving goals (the paper's tree) costs more than the straight-line estimate.
    assert run.report.practical_cost > run.report.estimated_cost


def test_speed_never_exceeds_u_max():
    params = SimParams(RuleParams(u_max=3.0))
    (run,) = simulate_conversion(paper.random_start(N, 1), CIRCLE, "center", params=params, seed=1)
    steps = np.linalg.norm(np.diff(run.trajectory, axis=0), axis=-1)
    assert steps.max() <= 3.0 + 1e-9


def test_same_seed_same_run_and_another_seed_another():
    start = paper.random_start(N, 2)
    a = simulate_conversion(start, SQUARE, "leader", seed=2)[0]
    b = simulate_conversion(start, SQUARE, "leader", seed=2)[0]
    c = simulate_conversion(start, SQUARE, "leader", seed=3)[0]
    assert (a.trajectory == b.trajectory).all()
    assert a.report == b.report
    assert not np.array_equal(a.trajectory[-1], c.trajectory[-1])


def test_far_center_approaches_then_forms():
    start = paper.random_start(N, 4)
    runs = simulate_conversion(start, CIRCLE, "center", center=np.array([-900.0, 0.0]), seed=4)
    assert [run.phase.kind for run in runs] == ["approach", "center"]
    assert all(run.report.reached and run.report.collisions == 0 for run in runs)
    moved = runs[0].trajectory[-1] - start
    # They moved together: everybody by about the same translation.
    assert np.abs(moved - moved.mean(axis=0)).max() < 5.0
    assert runs[1].trajectory[-1].mean(axis=0) == pytest.approx([-900.0, 0.0], abs=2.0)


def test_an_approach_ends_when_the_centroid_is_there_not_when_the_last_arrives():
    grid = np.stack(np.meshgrid(np.arange(15.0), np.arange(14.0)), -1).reshape(-1, 2) * 20.0
    translation = np.array([30.0, 0.0])
    goals = grid + translation
    goals[0] -= [300.0, 0.0]  # a straggler: 54 slots at U_max to its goal, the others 6
    phase = Phase("approach", PhaseKind.APPROACH, goals, 0.0, translation=translation)
    formation = formations.circle(len(grid), 28800.0 * len(grid) / 15)
    run = run_phase(grid, phase, formation, SimParams(), seed=0)
    assert run.report.reached and run.report.collisions == 0
    assert run.report.slots < 30
    final = run.trajectory[-1]
    assert np.linalg.norm(final[0] - goals[0]) > 100.0
    assert np.linalg.norm(final[1:] - goals[1:], axis=1).max() < 2 * RuleParams().ring_width


def test_leader_then_center_refines_the_formation():
    runs = simulate_conversion(paper.random_start(N, 6), SQUARE, "leader-center", seed=6)
    assert [run.phase.kind for run in runs] == ["leader", "center"]
    assert all(run.report.reached for run in runs)


def test_the_paper_scenario_runs_every_conversion():
    runs = simulate_scenario(paper.random_start(N, 0), PAPER, seed=0)
    names = [run.phase.name for run in runs]
    assert names == [
        "square (leader)",
        "circle (center)",
        "triangle (center)",
        "approach",
        "circle (center)",
    ]
    assert all(run.report.reached and run.report.collisions == 0 for run in runs)
    # Phases follow on: each starts where the last ended.
    for before, after in zip(runs, runs[1:], strict=False):
        assert (before.trajectory[-1] == after.trajectory[0]).all()


def test_a_slot_limit_ends_an_unreached_phase():
    params = SimParams(max_slots=5)
    (run,) = simulate_conversion(paper.random_start(N, 0), CIRCLE, "center", params=params)
    assert not run.report.reached and run.report.slots == 5


def test_nonsense_simulator_parameters_are_refused():
    with pytest.raises(InputError, match="collision distance"):
        SimParams(collision_distance=-1.0)
    with pytest.raises(InputError, match="max_slots"):
        SimParams(max_slots=0)


def simulate_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "gcs.cli", "simulate", *args],
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.mark.process
def test_simulate_cli_json_and_plot(tmp_path):
    png = tmp_path / "run.png"
    result = simulate_cli("--formation", "square", "--mode", "leader", "--json", "--plot", str(png))
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    for name in (
        "estimated_cost",
        "practical_cost",
        "formation_bias",
        "slots",
        "min_separation",
        "collisions",
        "reached",
    ):
        assert name in report and name in report["phases"][0]
    assert report["reached"] is True and report["collisions"] == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


@pytest.mark.process
def test_simulate_cli_loses_states_when_asked():
    runs = [
        simulate_cli("--mode", "leader", "--json", *loss) for loss in ([], ["--state-loss", "0.3"])
    ]
    fresh, lossy = (json.loads(run.stdout) for run in runs)
    assert lossy["reached"] and lossy["collisions"] == 0
    assert lossy["practical_cost"] != fresh["practical_cost"]


@pytest.mark.process
def test_simulate_cli_table_and_far_center():
    result = simulate_cli("--formation", "circle", "--center", "-600,0", "--vehicles", "8")
    assert result.returncode == 0, result.stderr
    assert "approach" in result.stdout and "circle (center)" in result.stdout


@pytest.mark.process
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--bits", "0.5"], "b must be >= 1"),
        (["--radius", "0"], "R (radius) must be > 0"),
        (["--sigma", "-1"], "sigma must be >= 0"),
        (["--u-max", "0"], "U_max must be > 0"),
        (["--measurements", "0"], "measurements n must be >= 1"),
        (["--l0", "300"], "l0 must be in"),
        (["--stale-slots", "-1"], "stale slots must be >= 0, got -1"),
        (["--state-loss", "1"], "state loss must be in [0, 1), got 1.0"),
        (["--state-loss", "-0.1"], "state loss must be in [0, 1), got -0.1"),
        (["--state-loss", "nan"], "state loss must be in [0, 1), got nan"),
    ],
)
def test_simulate_cli_refuses_nonsense(args, message):
    result = simulate_cli(*args)
    assert result.returncode == 2 and len(result.stderr.strip().splitlines()) == 1
    assert message in result.stderr and "Traceback" not in result.stderr
