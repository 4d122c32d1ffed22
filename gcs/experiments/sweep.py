"""`formation experiment sweep`: the batch simulator over a grid of options (grid.py), every figure
of the conversion it reports with its mean and spread over the trials, and the bounds on the
formation bias.

Trial t draws its start and its sensing noise from (seed, t), the same at every point with the
same number of vehicles (common random numbers), so the points differ by their options, not by
their draws. The bias experiment flies its trials with `fly` too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.evaluation import bounds
from gcs.evaluation.batch_simulator import PhaseRun, simulate_conversion
from gcs.evaluation.report import REPORT_NAMES, conversion_figures
from gcs.experiments.grid import Axis, Grid, Point, Setting
from gcs.experiments.output import Table, cost, markdown_table, number
from gcs.experiments.running import Config, TrialRunner, trial_seeds
from gcs.experiments.stats import spread
from vehicle_sim import paper
from vehicle_sim.params import RuleParams

FULL_TRIALS, QUICK_TRIALS = 10, 3


def fly(setting: Setting, seed: int, trial: int) -> list[PhaseRun]:
    """One trial: a random start and a noise seed from (seed, trial), the conversion flown."""
    (trial_seed,) = trial_seeds(seed, trial)
    start = paper.random_start(setting.vehicles, trial_seed, paper.start_side_for(setting.vehicles))
    return simulate_conversion(
        start, setting.formation, setting.mode, params=setting.params, seed=trial_seed
    )


def trial(task: tuple[Setting, int, int]) -> dict:
    """Worker: the whole conversion's figures (REPORT_NAMES) of one trial at one point; task =
    (setting, seed, trial)."""
    return conversion_figures([run.report for run in fly(*task)])


def rule_bounds(rule: RuleParams) -> tuple[float, float]:
    """theorem1 (eq 24 as published) and the corrected bound at the rule's n, sigma, b and l0."""
    where = (rule.measurements, rule.sigma, rule.bits, rule.l0)
    return float(bounds.theorem1(*where)), float(bounds.corrected_bound(*where))


@dataclass(frozen=True)
class PointResult:
    point: Point
    trials: tuple[dict, ...]
    theorem1: float
    corrected: float

    def values(self, figure: str) -> np.ndarray:
        return np.array([t[figure] for t in self.trials], dtype=float)

    def spread(self, figure: str) -> tuple[float, float]:
        """Mean and sample standard deviation over the trials."""
        mean, deviation, _ = spread(self.values(figure))
        return mean, deviation


@dataclass(frozen=True)
class SweepResult:
    seed: int
    trials: int
    grid: Grid
    points: tuple[PointResult, ...]


def compute(grid: Grid, config: Config, runner: TrialRunner) -> SweepResult:
    trials = config.trials_or(FULL_TRIALS, QUICK_TRIALS)
    tasks = [(p.setting, config.seed, t) for p in grid.points for t in range(trials)]
    figures = runner.map(trial, tasks, "sweep")
    points = []
    for k, p in enumerate(grid.points):
        mine = tuple(figures[k * trials : (k + 1) * trials])
        points.append(PointResult(p, mine, *rule_bounds(p.setting.params.rule)))
    return SweepResult(config.seed, trials, grid, tuple(points))


def figure_files(result: SweepResult) -> list[str]:
    return [f"sweep_{axis.name}.png" for axis in result.grid.varied]


def tables(result: SweepResult) -> dict[str, Table]:
    names = tuple(a.name for a in result.grid.axes)
    trial_rows, point_rows = [], []
    for p in result.points:
        for t, figures in enumerate(p.trials):
            trial_rows.append((*p.point.values, t, *(figures[f] for f in REPORT_NAMES)))
        spreads = (value for f in REPORT_NAMES for value in p.spread(f))
        point_rows.append((*p.point.values, len(p.trials), *spreads, p.theorem1, p.corrected))
    spread_header = tuple(f"{f}_{s}" for f in REPORT_NAMES for s in ("mean", "std"))
    return {
        "trials": Table((*names, "trial", *REPORT_NAMES), tuple(trial_rows)),
        "points": Table(
            (*names, "trials", *spread_header, "theorem1", "corrected"), tuple(point_rows)
        ),
    }


def _cell(p: PointResult, figure: str) -> str:
    """A figure's mean and spread, or for a yes/no figure the trials for which it holds."""
    if isinstance(p.trials[0][figure], bool):
        return f"{sum(t[figure] for t in p.trials)}/{len(p.trials)}"
    fmt = cost if figure.endswith("cost") else number
    mean, deviation = p.spread(figure)
    return f"{fmt(mean)} ± {fmt(deviation)}"


def _point_table(result: SweepResult) -> str:
    rows = [
        (*p.point.values, *(_cell(p, f) for f in REPORT_NAMES), p.theorem1, p.corrected)
        for p in result.points
    ]
    names = tuple(a.name for a in result.grid.axes)
    header = (*names, *(f.replace("_", " ") for f in REPORT_NAMES), "theorem1", "corrected")
    formats = [str] * (len(names) + len(REPORT_NAMES)) + [number, number]
    return markdown_table(header, rows, formats)


def _axis_line(axis: Axis) -> str:
    return f"- {axis.name}: {', '.join(map(str, axis.values))}"


def summary(result: SweepResult) -> str:
    grid = result.grid
    varied = " x ".join(a.name for a in grid.varied) or "one point"
    axes = "\n".join(_axis_line(a) for a in grid.axes)
    figures = (
        "\n".join(
            f"- `{name}`: every figure against {axis.name}"
            for name, axis in zip(figure_files(result), grid.varied, strict=True)
        )
        or "None: no option takes more than one value."
    )
    return f"""# Sweep: {varied}

{result.trials} trials per point (seed {result.seed}), {len(grid.points)} points, the grid of

{axes}

Every other option is at `formation simulate`'s default. A trial flies `formation simulate`'s
conversion from a random start; trial t draws its start and its sensing noise from (seed, t),
the same at every point with the same number of vehicles, so the points differ by their options
and not by their draws.

The figures are the whole conversion's, as `formation simulate` sums them up: the costs and the
slots added over its phases, the formation bias at its end (eq 14), the smallest separation, the
colliding pairs, and whether every phase was reached. A cell is the mean ± the sample standard
deviation over the trials; "reached" counts the trials. theorem1 (eq 24 as published) and
corrected (docs/bounds.md) are the lower bounds on the formation bias at the point's n, sigma,
b = log2 n_r and l0; they model the paper's stop rule (`latch`, one batch of n samples decides),
not the re-sensing default.

## Points

{_point_table(result)}

## Figures

{figures}
"""
