"""Fig 6-9: the paper's scenario (section VIII.A), four snapshots and the costs per conversion."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.evaluation.batch_simulator import PhaseRun, simulate_scenario
from gcs.evaluation.report import REPORT_NAMES, SimParams
from gcs.experiments.output import Table, cost, markdown_table, number, yes_no
from gcs.experiments.running import Config, TrialRunner
from gcs.planning.formations import Tree
from gcs.planning.modes import PhaseKind
from gcs.planning.scenario import PAPER, Step
from vehicle_sim import paper

# The paper's estimated / practical cost for each conversion of PAPER, in order.
PAPER_COSTS = ((72000.0, 150860.0), (27211.0, 27470.0), (15642.0, 15652.0), (2.71e6, 2.76e6))
FIGURES = ("fig6", "fig7", "fig8", "fig9")


@dataclass(frozen=True)
class Conversion:
    """One scenario step as flown: its phases' runs (an approach, then forming, or forming)."""

    figure: str
    step: Step
    runs: tuple[PhaseRun, ...]
    paper: tuple[float, float]

    @property
    def label(self) -> str:
        target = "center " + str(self.step.center) if self.step.center else "system's choice"
        return f"{self.step.formation} ({self.step.mode} mode, {target})"

    @property
    def trajectory(self) -> np.ndarray:
        """Positions (slots + 1, n, 2) over all phases, each phase's first row dropped after the
        first phase (it is the previous phase's last)."""
        parts = [self.runs[0].trajectory] + [run.trajectory[1:] for run in self.runs[1:]]
        return np.concatenate(parts)

    @property
    def estimated_phases(self) -> float:
        """Eq 2 or 3 summed over the phases (the approach counts n |translation|^2)."""
        return sum(run.report.estimated_cost for run in self.runs)

    @property
    def practical_phases(self) -> float:
        return sum(run.report.practical_cost for run in self.runs)

    @property
    def estimated_straight(self) -> float:
        """Squared straight-line distance from each robot's start to its final goal, summed."""
        start, goals = self.runs[0].trajectory[0], self.runs[-1].final_goals
        return float(np.sum((start - goals) ** 2))

    @property
    def practical_whole(self) -> float:
        """Squared length of each robot's whole path over all phases, summed."""
        steps = np.diff(self.trajectory, axis=0)
        return float(np.sum(np.hypot(steps[..., 0], steps[..., 1]).sum(axis=0) ** 2))

    def snapshot_slots(self) -> tuple[int, int, int, int]:
        """Start, two moments during, reached: thirds of one phase, or the middle of the first
        phase (the approach) and of the last (forming)."""
        slots = [run.report.slots for run in self.runs]
        total = sum(slots)
        if len(slots) == 1:
            return 0, round(total / 3), round(2 * total / 3), total
        return 0, slots[0] // 2, total - slots[-1] // 2, total


@dataclass(frozen=True)
class Illustration:
    seed: int
    conversions: tuple[Conversion, ...]


def fly(seed: int) -> list[PhaseRun]:
    """The paper's scenario from random_start(15, seed), at the paper's illustration settings,
    with the paper's reference tree."""
    scenario = PAPER.with_tree(Tree.PAPER)
    return simulate_scenario(paper.random_start(PAPER.vehicles, seed), scenario, SimParams(), seed)


def group(runs: list[PhaseRun]) -> list[tuple[PhaseRun, ...]]:
    """Runs grouped by conversion: an approach phase joins the forming phase after it."""
    groups, pending = [], []
    for run in runs:
        pending.append(run)
        if run.phase.kind != PhaseKind.APPROACH:
            groups.append(tuple(pending))
            pending = []
    return groups


def compute(config: Config, runner: TrialRunner) -> Illustration:
    seed = config.seed
    (runs,) = runner.map(fly, [seed], "illustration")
    groups = group(runs)
    conversions = tuple(
        Conversion(figure, step, runs_, paper)
        for figure, step, runs_, paper in zip(
            FIGURES, PAPER.steps, groups, PAPER_COSTS, strict=True
        )
    )
    return Illustration(seed, conversions)


def figure_files(result: Illustration) -> list[str]:
    return [f"{c.figure}_{c.step.formation}_{c.step.mode}.png" for c in result.conversions]


PHASE_HEADER = ("figure", "phase", *REPORT_NAMES)
CONVERSION_HEADER = (
    "figure",
    "conversion",
    "phases",
    "estimated_phases",
    "practical_phases",
    "estimated_straight",
    "practical_whole",
    "paper_estimated",
    "paper_practical",
    "snapshot_slots",
)


def tables(result: Illustration) -> dict[str, Table]:
    phases, conversions, trajectory = [], [], []
    slot = 0
    for index, c in enumerate(result.conversions):
        for run in c.runs:
            r = run.report
            phases.append(
                (c.figure, r.name, r.estimated_cost, r.practical_cost, r.formation_bias, r.slots)
                + (r.min_separation, r.collisions, r.reached)
            )
        snapshots = " ".join(str(s) for s in c.snapshot_slots())
        conversions.append(
            (c.figure, c.label, len(c.runs), c.estimated_phases, c.practical_phases)
            + (c.estimated_straight, c.practical_whole, *c.paper, snapshots)
        )
        path = c.trajectory
        for k in range(0 if index == 0 else 1, len(path)):
            for robot, (x, y) in enumerate(path[k]):
                trajectory.append((slot + k, c.figure, robot, float(x), float(y)))
        slot += len(path) - 1
    return {
        "conversions": Table(CONVERSION_HEADER, tuple(conversions)),
        "phases": Table(PHASE_HEADER, tuple(phases)),
        "trajectory": Table(("slot", "figure", "robot", "x", "y"), tuple(trajectory)),
    }


def summary(result: Illustration) -> str:
    rows = [
        (c.figure, c.label, c.estimated_phases, c.practical_phases)
        + (c.practical_phases / c.estimated_phases, c.estimated_straight, c.practical_whole)
        + (c.practical_whole / c.estimated_straight, *c.paper, c.paper[1] / c.paper[0])
        for c in result.conversions
    ]
    conversion_table = markdown_table(
        ("fig", "conversion", "estimated", "practical", "ratio", "straight est.", "whole path")
        + ("ratio", "paper est.", "paper pract.", "paper ratio"),
        rows,
        [str, str, cost, cost, number, cost, cost, number, cost, cost, number],
    )
    phase_rows = [
        (c.figure, run.report.name, run.report.estimated_cost, run.report.practical_cost)
        + (run.report.formation_bias, run.report.slots, run.report.collisions)
        + (run.report.min_separation, run.report.reached)
        for c in result.conversions
        for run in c.runs
    ]
    phase_table = markdown_table(
        ("fig", "phase", "estimated", "practical", "bias", "slots", "collisions", "min sep.")
        + ("reached",),
        phase_rows,
        [str, str, cost, cost, number, str, str, number, yes_no],
    )
    figures = "\n".join(f"- `{name}`" for name in figure_files(result))
    start = f"{paper.VEHICLES} robots from `random_start({paper.VEHICLES}, {result.seed})`"
    return f"""# Illustration (paper Fig 6-9)

The paper's scenario ({start}, S = {paper.AREA:g}, R = 300,
b = 7, sigma = 1): square with a leader, then circle, triangle (system's center, Theorem 2),
then circle around the far center (-100, 0). Costs are sums of squared metres.

- estimated, practical: summed over the conversion's phases; a phase's estimate is eq 2 or 3
  (an approach phase: n |translation|^2), its practical cost the sum over robots of the squared
  length of the path flown in it.
- straight est., whole path: per robot, the squared straight distance from its start to its
  final goal, and the squared length of its whole path over all phases. This is how the paper
  reads Fig 9 (an approach then forming): its practical cost "includes" moving near the center
  first. For one-phase conversions the two readings differ only by where the goals ended up.

## Estimated vs practical cost per conversion

{conversion_table}

## Phases

{phase_table}

## Figures

Four snapshots per conversion (start, two moments during, reached):

{figures}
"""
