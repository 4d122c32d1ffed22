"""`formation experiment` at --quick settings: the files, determinism, and the paper's trends.

One quick run of everything in this process (one worker) and one through the real CLI in a
child process (two workers); they must write identical CSVs.
"""

import csv
import subprocess
import sys

import numpy as np
import pytest

from gcs.cli import main
from gcs.experiments.illustration import group
from gcs.experiments.running import trial_seeds

NAMES = ("illustration", "cost-comparison", "bias")
FILES = {
    "illustration": (
        "conversions.csv",
        "phases.csv",
        "trajectory.csv",
        "summary.md",
        "fig6_square_leader.png",
        "fig7_circle_center.png",
        "fig8_triangle_center.png",
        "fig9_circle_center.png",
    ),
    "cost-comparison": (
        "trials.csv",
        "stats.csv",
        "summary.md",
        "fig10_square_leader.png",
        "fig11_circle_center.png",
    ),
    "bias": (
        "trials.csv",
        "points.csv",
        "fits.csv",
        "summary.md",
        "fig12a_bias_vs_n.png",
        "fig12b_bias_vs_sigma.png",
        "fig12c_bias_vs_b.png",
        "fig12_bias_vs_noise.png",
    ),
}


def read_csv(path):
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def child(tmp_path_factory):
    """`formation experiment all --quick` through the real CLI in a child process, two workers;
    started first so that it runs while this process runs its own quick run."""
    out = tmp_path_factory.mktemp("child")
    command = [sys.executable, "-m", "gcs.cli", "experiment", "all", "--quick"]
    process = subprocess.Popen(
        [*command, "--workers", "2", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    yield process, out
    if process.poll() is None:
        process.kill()
        process.communicate()


@pytest.fixture(scope="module")
def quick(child, tmp_path_factory):
    """`formation experiment all --quick`, in this process, one worker."""
    out = tmp_path_factory.mktemp("quick")
    assert main(["experiment", "all", "--quick", "--workers", "1", "--out", str(out)]) == 0
    return out


@pytest.mark.process
def test_every_file_is_written_and_every_csv_parses(quick):
    for name, files in FILES.items():
        for file in files:
            path = quick / name / file
            assert path.stat().st_size > 0, path
            if file.endswith(".png"):
                assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
            if file.endswith(".csv"):
                rows = read_csv(path)
                assert rows, path
                for row in rows:
                    for key, value in row.items():
                        if key.endswith(("cost", "bias", "mean", "_se", "theorem1", "corrected")):
                            assert np.isfinite(float(value)), (path, key, value)


@pytest.mark.process
def test_the_cli_in_a_child_process_writes_the_same_numbers(quick, child):
    process, out = child
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    assert stdout.split() == [str(out / name / "summary.md") for name in NAMES]
    for name, files in FILES.items():
        for file in (f for f in files if f.endswith(".csv")):
            assert (out / name / file).read_text() == (quick / name / file).read_text()


@pytest.mark.process
def test_a_trial_depends_only_on_seed_and_trial(quick, tmp_path):
    for seed in (0, 1):
        out = tmp_path / str(seed)
        argv = ["experiment", "cost-comparison", "--trials", "1", "--seed", str(seed)]
        assert main([*argv, "--workers", "1", "--out", str(out)]) == 0
    rows = read_csv(quick / "cost-comparison" / "trials.csv")
    first = [row for row in rows if row["trial"] == "0"]
    assert read_csv(tmp_path / "0" / "trials.csv") == first
    assert read_csv(tmp_path / "1" / "trials.csv") != first
    assert trial_seeds(0, 3, 2) == trial_seeds(0, 3, 2) != trial_seeds(0, 4, 2)


@pytest.mark.process
def test_illustration_reports_the_four_conversions_and_the_far_center_phases(quick):
    conversions = read_csv(quick / "illustration" / "conversions.csv")
    assert [row["figure"] for row in conversions] == ["fig6", "fig7", "fig8", "fig9"]
    assert [int(row["phases"]) for row in conversions] == [1, 1, 1, 2]
    phases = read_csv(quick / "illustration" / "phases.csv")
    assert [row["phase"] for row in phases if row["figure"] == "fig9"] == [
        "approach",
        "circle (center)",
    ]
    assert all(row["reached"] == "True" for row in phases)
    far = conversions[-1]
    summed = sum(float(row["estimated_cost"]) for row in phases if row["figure"] == "fig9")
    assert float(far["estimated_phases"]) == pytest.approx(summed)
    # The detour through the approach costs more than the straight line (paper, Fig 9).
    assert float(far["practical_whole"]) > float(far["estimated_straight"])
    summary = (quick / "illustration" / "summary.md").read_text()
    for number in ("72,000", "150,860", "27,211", "27,470", "15,642", "15,652", "2.71e+06"):
        assert number in summary


def test_group_joins_an_approach_to_the_forming_phase_after_it():
    class Run:
        def __init__(self, kind):
            self.phase = type("P", (), {"kind": kind})()

    runs = [Run("leader"), Run("center"), Run("approach"), Run("center")]
    assert [len(g) for g in group(runs)] == [1, 1, 2]


@pytest.mark.process
def test_hungarian_is_cheaper_than_fixed_and_random_on_average(quick):
    rows = read_csv(quick / "cost-comparison" / "trials.csv")
    for case in ("square-leader", "circle-center"):
        for kind in ("estimated_cost", "practical_cost"):
            mean = {}
            for strategy in ("hungarian", "fixed", "random"):
                chosen = [r for r in rows if r["case"] == case and r["strategy"] == strategy]
                mean[strategy] = np.mean([float(r[kind]) for r in chosen])
            assert mean["hungarian"] < mean["fixed"], (case, kind, mean)
            assert mean["hungarian"] < mean["random"], (case, kind, mean)


def sweep(quick, key):
    """(swept values, mean bias per point, fitted slope) of one bias sweep."""
    points = [r for r in read_csv(quick / "bias" / "points.csv") if r["sweep"] == key]
    column = {"a": "n", "b": "sigma", "c": "b"}[key]
    values = np.array([float(r[column]) for r in points])
    means = np.array([float(r["bias_mean"]) for r in points])
    (fit,) = [r for r in read_csv(quick / "bias" / "fits.csv") if r["sweep"] == key]
    return values, means, float(fit["slope"])


@pytest.mark.process
def test_bias_falls_with_the_number_of_measurements(quick):
    n, bias, slope = sweep(quick, "a")
    assert n[0] < n[-1] and bias[-1] < bias[0]
    assert slope > 0  # bias rises with sigma/sqrt(n), so falls with n


@pytest.mark.process
def test_bias_falls_with_the_bits_of_quantisation(quick):
    b, bias, slope = sweep(quick, "c")
    assert b[0] < b[-1] and bias[-1] < bias[0]
    assert slope > 0  # bias rises with the ring width R/n_r = R 2^-b, so falls with b


@pytest.mark.process
def test_bias_rises_with_sigma(quick):
    sigma, bias, slope = sweep(quick, "b")
    assert sigma[0] < sigma[-1] and bias[-1] > bias[0]
    assert slope > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["experiment", "bias", "--trials", "0"], "--trials must be at least 1"),
        (["experiment", "illustration", "--trials", "3"], "--trials does not apply"),
        (["experiment", "all", "--workers", "0"], "--workers must be at least 1"),
        (["experiment", "bias", "--seed", "-1"], "--seed must be >= 0"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, capsys, tmp_path):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert message in error and error.count("\n") == 1


def test_an_output_path_that_is_a_file_is_refused(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert main(["experiment", "illustration", "--out", str(blocker / "sub")]) == 2
    assert "cannot create output directory" in capsys.readouterr().err


def test_an_unknown_experiment_is_refused_by_the_parser(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["experiment", "fig13"])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.count("\n") == 1
