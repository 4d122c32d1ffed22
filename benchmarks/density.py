"""The paper scenario at the paper's density, with and without giving way (RuleParams.give_way).

n vehicles from random_start(n, seed) in a square of side start_side_for(n) fly the paper's
scenario scaled to n (gcs.planning.scenario.paper_scenario: the square with a leader, then the
circle, the triangle and the circle around the far center, an approach phase before the last) in
the batch simulator, once per seed, with the default rule and with give_way 0 (the rule of before,
the baseline) on the same starts and seeds. Per n, case and phase: how many seeds reached, the slots
of each seed ("-": not reached within --max-slots), practical / estimated cost (mean over the
seeds), collisions (all seeds) and the smallest separation; then per n and case the phases reached
and the mean wall time of one scenario. The tables are docs/follower-rule.md's; the PNG
(out/benchmarks/density.png by default) plots slots per phase and the cost ratio against n.

Run: python benchmarks/density.py [--sizes 200 250 500 1000] [--seeds 3] [--workers 2]
[--max-slots 3000] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np
from leader_tree import add_swarm_options, fly_all, log_axes, plot_if_asked
from quick import parse_args

from gcs.evaluation.batch_simulator import simulate_scenario
from gcs.evaluation.report import PhaseReport, SimParams
from gcs.output.plots import plt, save
from gcs.output.tables import format_table
from gcs.planning.scenario import paper_scenario
from vehicle_sim import paper
from vehicle_sim.params import RuleParams

FULL = {"sizes": [200, 250, 500, 1000], "seeds": 3, "max_slots": 3000,
        "plot": "out/benchmarks/density.png"}  # fmt: skip
QUICK = {"sizes": [15, 40], "seeds": 1, "max_slots": 300, "plot": None}
CASES = (("give way", RuleParams()), ("no give way (before)", RuleParams(give_way=0.0)))
HEADERS = ["n", "case", "phase", "reached", "slots by seed", "practical / estimated",
           "collisions", "min separation (m)"]  # fmt: skip
SUMMARY = ["n", "case", "phases reached", "collisions", "wall (s)"]


@dataclass(frozen=True)
class Flight:
    """The scenario flown from one seed's start with one case's rule."""

    n: int
    case: str
    seed: int
    reports: tuple[PhaseReport, ...]
    wall_s: float


def fly(task: tuple[int, str, int, int]) -> Flight:
    """Worker: task = (n, case, seed, max_slots)."""
    n, case, seed, max_slots = task
    start = paper.random_start(n, seed, side=paper.start_side_for(n))
    params = SimParams(dict(CASES)[case], max_slots=max_slots)
    began = time.perf_counter()
    runs = simulate_scenario(start, paper_scenario(n), params, seed)
    return Flight(n, case, seed, tuple(run.report for run in runs), time.perf_counter() - began)


def _slots(report: PhaseReport) -> str:
    return str(report.slots) if report.reached else "-"


def rows_of(flights: list[Flight], sizes: list[int]) -> tuple[list[list], list[list]]:
    """One row per n, case and phase, and one per n and case, over the seeds."""
    by = {(f.n, f.case, f.seed): f for f in flights}
    seeds = sorted({f.seed for f in flights})
    rows, summary = [], []
    for n in sizes:
        for case, _ in CASES:
            mine = [by[n, case, seed] for seed in seeds]
            for k, first in enumerate(mine[0].reports):
                reports = [flight.reports[k] for flight in mine]
                rows.append(
                    [
                        n,
                        case,
                        first.name,
                        f"{sum(r.reached for r in reports)}/{len(reports)}",
                        " ".join(_slots(r) for r in reports),
                        float(np.mean([r.practical_cost / r.estimated_cost for r in reports])),
                        sum(r.collisions for r in reports),
                        min(r.min_separation for r in reports),
                    ]
                )
            every = [r for flight in mine for r in flight.reports]
            summary.append(
                [
                    n,
                    case,
                    f"{sum(r.reached for r in every)}/{len(every)}",
                    sum(r.collisions for r in every),
                    float(np.mean([flight.wall_s for flight in mine])),
                ]
            )
    return rows, summary


def plot(flights: list[Flight], max_slots: int, path: str) -> None:
    """Slots of every phase (not reached: crossed, at the limit) and its practical / estimated
    cost against n, the cases a little apart along n so that they do not hide each other."""
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 5))
    for k, ((case, _), colour) in enumerate(zip(CASES, ("tab:blue", "tab:red"), strict=True)):
        reports = [(f.n, r) for f in flights if f.case == case for r in f.reports]
        n = np.array([size for size, _ in reports]) * 1.04 ** (2 * k - 1)
        reached = np.array([r.reached for _, r in reports])
        slots = np.array([r.slots for _, r in reports])
        left.scatter(n[reached], slots[reached], color=colour, label=case)
        left.scatter(n[~reached], slots[~reached], color=colour, marker="x")
        right.scatter(n, [r.practical_cost / r.estimated_cost for _, r in reports], color=colour)
    left.axhline(max_slots, color="black", ls=":", label="slot limit (x: not reached)")
    left.set_ylabel("slots of a phase")
    right.set_ylabel("practical / estimated cost of a phase")
    log_axes(left, right)
    left.legend()
    figure.tight_layout()
    save(figure, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_swarm_options(parser)
    args = parse_args(parser, FULL, QUICK)
    flights = fly_all(args, CASES, fly, "paper scenario by density")
    rows, summary = rows_of(flights, args.sizes)
    print(format_table(HEADERS, rows))
    print()
    print(format_table(SUMMARY, summary))
    plot_if_asked(args, plot, flights)


if __name__ == "__main__":
    main()
