"""Fig 10, 11: Hungarian vs fixed vs random arrangement (section VIII.B), estimated and flown.

Each trial draws one random start and flies six phases from it: the square with a leader and
the circle around the centroid, each arranged three ways. All three strategies of a case fly
from the same start with the same sensing noise, so their costs compare pairwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs.evaluation.batch_simulator import run_phase
from gcs.evaluation.report import REPORT_NAMES, PhaseReport, SimParams
from gcs.experiments.output import Table, cost, markdown_table, number
from gcs.experiments.running import Config, TrialRunner, trial_seeds
from gcs.experiments.stats import spread
from gcs.planning import formations
from gcs.planning.assignment import (
    Arrangement,
    assign_center,
    assign_fixed,
    assign_leader,
    assign_random,
)
from gcs.planning.formations import Tree
from gcs.planning.modes import Mode
from gcs.planning.orders import on_the_wire
from gcs.planning.plan import Phase
from vehicle_sim import paper

CASES = (("square", Mode.LEADER), ("circle", Mode.CENTER))
STRATEGIES = ("hungarian", "fixed", "random")
FULL_TRIALS, QUICK_TRIALS = 200, 8
FIGURES = {"square-leader": "fig10_square_leader.png", "circle-center": "fig11_circle_center.png"}
TRIAL_HEADER = ("trial", "case", "strategy", *REPORT_NAMES)


@dataclass(frozen=True)
class TrialRow:
    """One flown phase: trial, case ("square-leader" / "circle-center"), strategy, its report."""

    trial: int
    case: str
    strategy: str
    report: PhaseReport

    def cells(self) -> tuple:
        r = self.report
        return (self.trial, self.case, self.strategy, r.estimated_cost, r.practical_cost) + (
            r.formation_bias,
            r.slots,
            r.min_separation,
            r.collisions,
            r.reached,
        )


@dataclass(frozen=True)
class Stats:
    """One strategy in one case, over the trials."""

    case: str
    strategy: str
    trials: int
    estimated: tuple[float, float, float]  # mean, standard deviation, worst
    practical: tuple[float, float, float]
    reached: int
    with_collisions: int
    collision_pairs: int
    min_separation: float
    mean_slots: float
    cheapest_estimated: int  # trials in which this strategy had the lowest cost of the three
    cheapest_practical: int


@dataclass(frozen=True)
class CostComparison:
    seed: int
    trials: int
    rows: tuple[TrialRow, ...]
    stats: tuple[Stats, ...]


def arrange(strategy: str, positions, formation, mode: Mode, seed: int) -> Arrangement:
    if strategy == "fixed":
        return assign_fixed(positions, formation, mode)
    if strategy == "random":
        return assign_random(positions, formation, seed, mode)
    return (
        assign_leader(positions, formation)
        if mode == Mode.LEADER
        else assign_center(positions, formation)
    )


def trial(task: tuple[int, int]) -> list[TrialRow]:
    """Worker: the six runs of one trial; task = (seed, trial)."""
    seed, index = task
    start_seed, *permutation_seeds = trial_seeds(seed, index, 1 + len(CASES))
    start = paper.random_start(paper.VEHICLES, start_seed)
    reported = on_the_wire(start)  # the GCS plans from positions as reported over the link
    rows = []
    for (shape, mode), permutation_seed in zip(CASES, permutation_seeds, strict=True):
        formation = formations.make(shape, paper.VEHICLES, paper.AREA)
        for strategy in STRATEGIES:
            arrangement = arrange(strategy, reported, formation, mode, permutation_seed)
            name = f"{shape} ({mode}, {strategy})"
            goals, estimate = arrangement.goals, arrangement.cost
            phase = Phase(name, mode, goals, estimate, arrangement=arrangement, tree=Tree.PAPER)
            report = run_phase(start, phase, formation, SimParams(), start_seed).report
            rows.append(TrialRow(index, f"{shape}-{mode}", strategy, report))
    return rows


def statistics(rows: tuple[TrialRow, ...]) -> tuple[Stats, ...]:
    """Per case and strategy: cost spread, reach, collisions, and how often it was cheapest."""
    stats = []
    for case in dict.fromkeys(row.case for row in rows):
        # costs[k, s, t]: cost kind k (estimated, practical), strategy s, trial t
        costs = np.array(
            [
                [
                    [getattr(r.report, kind) for r in rows if r.case == case and r.strategy == s]
                    for s in STRATEGIES
                ]
                for kind in ("estimated_cost", "practical_cost")
            ]
        )
        cheapest = costs.argmin(axis=1)
        for s, strategy in enumerate(STRATEGIES):
            reports = [r.report for r in rows if r.case == case and r.strategy == strategy]
            stats.append(
                Stats(
                    case,
                    strategy,
                    len(reports),
                    spread(costs[0, s]),
                    spread(costs[1, s]),
                    sum(r.reached for r in reports),
                    sum(r.collisions > 0 for r in reports),
                    sum(r.collisions for r in reports),
                    min(r.min_separation for r in reports),
                    float(np.mean([r.slots for r in reports])),
                    int(np.sum(cheapest[0] == s)),
                    int(np.sum(cheapest[1] == s)),
                )
            )
    return tuple(stats)


def compute(config: Config, runner: TrialRunner) -> CostComparison:
    trials = config.trials_or(FULL_TRIALS, QUICK_TRIALS)
    tasks = [(config.seed, t) for t in range(trials)]
    rows = tuple(row for rows in runner.map(trial, tasks, "cost-comparison") for row in rows)
    return CostComparison(config.seed, trials, rows, statistics(rows))


def tables(result: CostComparison) -> dict[str, Table]:
    stats = [
        (s.case, s.strategy, s.trials, *s.estimated, *s.practical, s.reached, s.with_collisions)
        + (s.collision_pairs, s.min_separation, s.mean_slots)
        + (s.cheapest_estimated, s.cheapest_practical)
        for s in result.stats
    ]
    header = ("case", "strategy", "trials", "estimated_mean", "estimated_std", "estimated_worst")
    header += ("practical_mean", "practical_std", "practical_worst", "reached")
    header += ("trials_with_collisions", "collision_pairs", "min_separation", "mean_slots")
    header += ("cheapest_estimated", "cheapest_practical")
    return {
        "trials": Table(TRIAL_HEADER, tuple(row.cells() for row in result.rows)),
        "stats": Table(header, tuple(stats)),
    }


def summary(result: CostComparison) -> str:
    cost_rows = [
        (s.case, s.strategy, *s.estimated, *s.practical, s.practical[0] / s.estimated[0])
        for s in result.stats
    ]
    cost_table = markdown_table(
        ("case", "strategy", "est. mean", "est. std", "est. worst", "pract. mean", "pract. std")
        + ("pract. worst", "pract./est."),
        cost_rows,
        [str, str, cost, cost, cost, cost, cost, cost, number],
    )
    n = result.trials
    safety_rows = [
        (s.case, s.strategy, f"{s.reached}/{n}", f"{s.with_collisions}/{n}", s.collision_pairs)
        + (s.min_separation, s.mean_slots, f"{s.cheapest_estimated}/{n}")
        + (f"{s.cheapest_practical}/{n}",)
        for s in result.stats
    ]
    safety_table = markdown_table(
        ("case", "strategy", "reached", "trials with collisions", "collision pairs")
        + ("min separation (m)", "mean slots", "cheapest (est.)", "cheapest (pract.)"),
        safety_rows,
        [str, str, str, str, str, number, number, str, str],
    )
    figures = "\n".join(f"- `{name}` ({case})" for case, name in FIGURES.items())
    robots = paper.VEHICLES
    return f"""# Cost comparison (paper Fig 10, 11)

{n} trials (seed {result.seed}), {robots} robots from a random start each, flown with the paper's
illustration settings (R = 300, b = 7, sigma = 1). Cases: the square with a leader (Hungarian:
the best leader and arrangement, eq 4 and 6; fixed and random: the robot given the leading slot
leads) and the circle around the centroid (eq 5 and 7). Fixed: robot i takes slot i; random: a
seeded random permutation per trial. Costs are sums of squared metres; the standard deviation is
the sample one.

## Cost per strategy

{cost_table}

## Reaching, collisions, and how often each strategy was the cheapest

A collision is two robots closer than 1 m (the safety distance of the rule is 5 m).

{safety_table}

## Figures

{figures}
"""
