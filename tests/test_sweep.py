"""`formation experiment sweep`: the grid, its files, that a point's trial is `formation
simulate`'s run and the bias experiment's, and bad input."""

from __future__ import annotations

import csv
import json
import subprocess

import numpy as np
import pytest
from harness import CLI

from gcs.cli import main
from gcs.evaluation import bounds
from gcs.evaluation.report import REPORT_NAMES
from gcs.experiments import bias
from gcs.experiments.grid import grid_of, options, parse_axis
from gcs.experiments.running import trial_seeds
from gcs.experiments.sweep import trial
from gcs.planning.modes import Mode
from protocol.errors import InputError

SWEEP = ["experiment", "sweep", "--vary", "sigma=0.5,2", "--vary", "vehicles=6,9"]
SWEEP += ["--vary", "u-max=4", "--trials", "2", "--workers", "1"]


def read_csv(path):
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    assert main([*SWEEP, "--out", str(out)]) == 0
    return out


def test_every_file_and_a_plot_per_option_with_more_than_one_value(swept):
    names = sorted(path.name for path in swept.iterdir())
    assert names == [
        "points.csv",
        "summary.md",
        "sweep_sigma.png",
        "sweep_vehicles.png",
        "trials.csv",
    ]
    for png in ("sweep_sigma.png", "sweep_vehicles.png"):
        assert (swept / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    trials = read_csv(swept / "trials.csv")
    assert [(r["sigma"], r["vehicles"], r["u-max"], r["trial"]) for r in trials] == [
        (sigma, vehicles, "4.0", t)
        for sigma in ("0.5", "2.0")
        for vehicles in ("6", "9")
        for t in ("0", "1")
    ]
    summary = (swept / "summary.md").read_text()
    assert "# Sweep: sigma x vehicles" in summary and "- u-max: 4.0" in summary


def test_a_points_figures_are_the_mean_and_spread_of_its_trials(swept):
    trials = read_csv(swept / "trials.csv")
    for point in read_csv(swept / "points.csv"):
        mine = [
            r for r in trials if (r["sigma"], r["vehicles"]) == (point["sigma"], point["vehicles"])
        ]
        assert int(point["trials"]) == len(mine) == 2
        for name in REPORT_NAMES:
            values = [
                float(r[name] == "True") if name == "reached" else float(r[name]) for r in mine
            ]
            assert float(point[f"{name}_mean"]) == pytest.approx(np.mean(values))
            assert float(point[f"{name}_std"]) == pytest.approx(np.std(values, ddof=1))
        sigma = float(point["sigma"])
        # The rule's defaults: n = 10 measurements, 128 rings (b = 7), l0 = 120.
        assert float(point["theorem1"]) == pytest.approx(bounds.theorem1(10, sigma, 7, 120))
        assert float(point["corrected"]) == pytest.approx(bounds.corrected_bound(10, sigma, 7, 120))


@pytest.mark.process
def test_a_trial_is_formation_simulate_at_the_trials_seed(swept):
    """Trial 1 at sigma = 2, 9 vehicles, U_max 4: `formation simulate` with the same options and
    the trial's seed gives the same figures, to the last digit."""
    (seed,) = trial_seeds(0, 1)
    argv = ["simulate", "--sigma", "2", "--vehicles", "9", "--u-max", "4", "--seed", str(seed)]
    done = subprocess.run([*CLI, *argv, "--json"], capture_output=True, text=True, check=True)
    simulated = json.loads(done.stdout)
    (row,) = [
        r
        for r in read_csv(swept / "trials.csv")
        if (r["sigma"], r["vehicles"], r["trial"]) == ("2.0", "9", "1")
    ]
    for name in REPORT_NAMES:
        assert row[name] == str(simulated[name]), name


def test_trials_share_their_start_across_points_with_the_same_vehicles(swept):
    """Common random numbers: the estimated cost depends only on the start and the formation."""
    trials = read_csv(swept / "trials.csv")
    for vehicles in ("6", "9"):
        for t in ("0", "1"):
            costs = {
                r["estimated_cost"] for r in trials if (r["vehicles"], r["trial"]) == (vehicles, t)
            }
            assert len(costs) == 1
    assert len({r["estimated_cost"] for r in trials}) == 4


def test_the_bias_experiment_flies_the_sweeps_trials():
    """Fig 12a's point n = 20 is the sweep point of the same options."""
    fixed = ["radius=200", "rings=200", "sigma=2", "bearing-sigma=0.05", "latch=yes"]
    grid = grid_of(["measurements=20", *fixed, "max-slots=500"], {"formation": "circle"})
    (point,) = grid.points
    setting = bias.setting(bias.Point(20, 2.0, 200), latch=True)
    assert (point.setting.params, point.setting.mode) == (setting.params, setting.mode)
    assert point.setting.vehicles == setting.vehicles
    assert np.array_equal(point.setting.formation.slots, setting.formation.slots)
    for t in range(2):
        figures = trial((point.setting, 0, t))
        result = bias.trial((setting, 0, t))
        assert figures["formation_bias"] == result.formation_bias
        assert (figures["slots"], figures["reached"]) == (result.slots, result.reached)


@pytest.mark.parametrize(
    ("text", "values"),
    [
        ("sigma=0.5:4:8", (0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0)),
        ("sigma=0.1:0.3:3", (0.1, 0.2, 0.3)),
        ("vehicles=5:30:6", (5, 10, 15, 20, 25, 30)),
        ("measurements=4,1,60", (4, 1, 60)),
        ("u_max=2", (2.0,)),
        ("latch=yes,no", (True, False)),
        ("mode=leader,center", ("leader", "center")),
        ("formation=circle,triangle", ("circle", "triangle")),
    ],
)
def test_values_are_a_list_or_a_range_through_the_options_own_type(text, values):
    axis = parse_axis(text)
    assert axis.values == values
    assert [type(v) for v in axis.values] == [type(v) for v in values]


@pytest.mark.parametrize(
    ("text", "check"),
    [
        ("u-max=2", lambda s: s.params.rule.u_max == 2),
        ("bits=5", lambda s: s.params.rule.rings == 32),
        ("max-slots=7", lambda s: s.params.max_slots == 7),
        ("collision-distance=2", lambda s: s.params.collision_distance == 2),
        ("state-loss=0.2", lambda s: s.params.state_loss == 0.2),
        ("stale-slots=4", lambda s: s.params.rule.stale_slots == 4),
        ("latch=yes", lambda s: s.params.rule.latch),
        ("vehicles=9", lambda s: s.vehicles == s.formation.size == 9),
        ("formation=triangle", lambda s: s.formation.name == "triangle"),
        ("mode=leader", lambda s: s.mode == Mode.LEADER),
    ],
)
def test_a_varied_option_reaches_the_setting(text, check):
    (point,) = grid_of([text]).points
    assert check(point.setting)


def test_every_rule_and_phase_option_of_formation_simulate_can_be_varied():
    known = options()
    for name in ("radius", "rings", "bits", "sectors", "u-max", "safety", "measurements"):
        assert name in known
    for name in ("sigma", "bearing-sigma", "l0", "latch", "stale-slots"):
        assert name in known
    assert {"collision-distance", "max-slots", "state-loss"} <= set(known)
    assert {"formation", "vehicles", "area", "mode"} <= set(known)
    assert not {"seed", "positions", "center", "leader"} & set(known)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--vary", "speed=1"], "unknown name 'speed'; known: formation, vehicles"),
        (["--vary", "sigma"], "expected NAME=VALUES"),
        (["--vary", "sigma="], "--vary sigma=: no values"),
        (["--vary", "sigma=1,,2"], "an empty value in the list"),
        (["--vary", "sigma=1:4"], "a range is FIRST:LAST:COUNT"),
        (["--vary", "sigma=1:4:x"], "a range is FIRST:LAST:COUNT"),
        (["--vary", "sigma=1:4:1"], "COUNT must be from 2 to 10000, got 1"),
        (["--vary", "sigma=1:4:1000000000"], "COUNT must be from 2 to 10000, got 1000000000"),
        (["--vary", "sigma=1,x"], "'x' is not a valid float"),
        (["--vary", "measurements=1:10:3"], "measurements takes whole numbers"),
        (["--vary", "formation=a:b:2"], "takes a list of values, not a range"),
        (["--vary", "mode=up"], "'up' is not one of leader, center, leader-center"),
        (["--vary", "latch=maybe"], "'maybe' is not one of yes"),
        (["--vary", "sigma=1,1"], "a value appears twice"),
        (["--vary", "sigma=-1,1"], "sweep point sigma=-1.0: sigma must be >= 0"),
        (["--vary", "l0=500"], "sweep point l0=500.0: l0 must be in (0, R=300.0)"),
        (["--vary", "vehicles=0,5"], "--vehicles must be at least 1"),
        (["--vary", "state-loss=0:1:3"], "state loss must be in [0, 1), got 1.0"),
        (["--vary", "sigma=1", "--vary", "sigma=2"], "sigma is given more than once"),
        (["--vary", "formation=circle", "--formation", "square"], "formation is given more"),
        ([], "a sweep needs at least one --vary"),
        (["--vary", "sigma=1", "--resense"], "--resense is the bias experiment's"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys, tmp_path):
    assert main(["experiment", "sweep", *argv, "--out", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1, error
    assert not (tmp_path / "out").exists()


def test_sweep_options_are_refused_for_the_papers_experiments(capsys, tmp_path):
    assert main(["experiment", "bias", "--vary", "sigma=1", "--mode", "leader"]) == 2
    assert "--vary, --mode: for `formation experiment sweep` only" in capsys.readouterr().err


def test_an_option_value_is_parsed_like_its_own_option():
    with pytest.raises(InputError, match="'1.5' is not a valid int"):
        parse_axis("vehicles=1.5")
