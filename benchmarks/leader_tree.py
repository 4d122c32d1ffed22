"""Leader mode at scale: the square with a leader by reference tree (the paper's chain, the
star), and center mode for the same swarms.

Swarms keep the paper's density (vehicle_sim.paper): n vehicles from random_start(n, seed) in a
square of side start_side_for(n) form a square of area area_for(n) in the batch simulator, once
per seed. Per n and case: the tree's depth and longest hop (m), how many seeds reached, the
slots of each seed ("-": not reached within --max-slots), the worst slots / center mode's slots
over the seeds both reached, practical / estimated cost (mean over the seeds), collisions (all
seeds) and the mean wall time of one run. The table is docs/follower-rule.md's; the PNG
(out/benchmarks/leader_tree.png by default) plots slots and cost ratio against n.

Run: python benchmarks/leader_tree.py [--sizes 15 100 200 500 1000] [--seeds 3] [--workers 2]
[--max-slots 3000] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from quick import parse_args

from gcs.evaluation.batch_simulator import simulate_conversion
from gcs.evaluation.report import PhaseReport, SimParams
from gcs.experiments.running import TrialRunner
from gcs.output.plots import plt, save
from gcs.output.tables import format_table
from gcs.planning import formations
from gcs.planning.formations import Tree
from gcs.planning.modes import Mode
from vehicle_sim import paper

FULL = {"sizes": [15, 100, 200, 500, 1000], "seeds": 3, "max_slots": 3000,
        "plot": "out/benchmarks/leader_tree.png"}  # fmt: skip
QUICK = {"sizes": [15, 40], "seeds": 1, "max_slots": 300, "plot": None}
CASES = (("center", None), ("leader, paper tree", Tree.PAPER), ("leader, star", Tree.STAR))
HEADERS = ["n", "case", "tree depth", "longest hop (m)", "reached", "slots by seed",
           "slots / center (worst)", "practical / estimated", "collisions", "wall (s)"]  # fmt: skip


@dataclass(frozen=True)
class Flight:
    """One case flown from one seed's start."""

    n: int
    case: str
    seed: int
    report: PhaseReport
    wall_s: float


def fly(task: tuple[int, str, int, int]) -> Flight:
    """Worker: task = (n, case, seed, max_slots)."""
    n, case, seed, max_slots = task
    tree = dict(CASES)[case]
    start = paper.random_start(n, seed, side=paper.start_side_for(n))
    formation = formations.square(n, paper.area_for(n))
    mode = Mode.CENTER if tree is None else Mode.LEADER
    began = time.perf_counter()
    (run,) = simulate_conversion(
        start,
        formation,
        mode,
        params=SimParams(max_slots=max_slots),
        seed=seed,
        tree=tree or Tree.STAR,
    )
    return Flight(n, case, seed, run.report, time.perf_counter() - began)


def tree_shape(n: int, tree: Tree | None) -> tuple[object, object]:
    """The depth and longest hop of the square's reference tree ("-" for center mode)."""
    if tree is None:
        return "-", "-"
    formation = formations.square(n, paper.area_for(n))
    parent = formations.reference_tree(formation, tree)
    follows = parent >= 0
    hops = np.linalg.norm(formation.slots[follows] - formation.slots[parent[follows]], axis=1)
    return int(formations.tree_depths(parent).max()), float(hops.max())


def rows_of(flights: list[Flight], sizes: list[int]) -> list[list]:
    """One row per n and case, over the seeds."""
    by = {(f.n, f.case, f.seed): f for f in flights}
    seeds = sorted({f.seed for f in flights})
    rows = []
    for n in sizes:
        center = [by[n, "center", seed].report for seed in seeds]
        for case, tree in CASES:
            reports = [by[n, case, seed].report for seed in seeds]
            ratios = [
                mine.slots / theirs.slots
                for mine, theirs in zip(reports, center, strict=True)
                if mine.reached and theirs.reached
            ]
            rows.append(
                [
                    n,
                    case,
                    *tree_shape(n, tree),
                    f"{sum(r.reached for r in reports)}/{len(reports)}",
                    " ".join(str(r.slots) if r.reached else "-" for r in reports),
                    max(ratios) if ratios else "-",
                    float(np.mean([r.practical_cost / r.estimated_cost for r in reports])),
                    sum(r.collisions for r in reports),
                    float(np.mean([by[n, case, seed].wall_s for seed in seeds])),
                ]
            )
    return rows


def plot(flights: list[Flight], max_slots: int, path: str) -> None:
    """Slots (unreached at the limit, crossed) and practical / estimated cost against n; the cases
    a little apart along n so that they do not hide each other."""
    figure, (left, right) = plt.subplots(1, 2, figsize=(12, 5))
    colours = ("grey", "tab:red", "tab:blue")
    for k, ((case, _), colour) in enumerate(zip(CASES, colours, strict=True)):
        mine = [f for f in flights if f.case == case]
        n = np.array([f.n for f in mine]) * 1.06 ** (k - 1)
        reached = np.array([f.report.reached for f in mine])
        slots = np.array([f.report.slots for f in mine])
        left.scatter(n[reached], slots[reached], color=colour, label=case)
        left.scatter(n[~reached], slots[~reached], color=colour, marker="x")
        ratio = [f.report.practical_cost / f.report.estimated_cost for f in mine]
        right.scatter(n, ratio, color=colour, label=case)
    left.axhline(max_slots, color="black", ls=":", label="slot limit (x: not reached)")
    left.set_ylabel("slots to reach the square")
    right.set_ylabel("practical / estimated cost")
    log_axes(left, right)
    left.legend()
    right.legend()
    figure.tight_layout()
    save(figure, path)


def log_axes(*axes) -> None:
    """Both scales logarithmic, the swarm's size along x."""
    for one in axes:
        one.set_xscale("log")
        one.set_yscale("log")
        one.set_xlabel("vehicles (paper's density)")


def add_swarm_options(parser: argparse.ArgumentParser) -> None:
    """--sizes, --seeds, --max-slots, --workers and --plot: swarms of several sizes, each flown
    from several seeds' starts."""
    parser.add_argument("--sizes", type=int, nargs="+")
    parser.add_argument("--seeds", type=int, help="seeds 0 .. SEEDS-1")
    parser.add_argument("--max-slots", type=int)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--plot", metavar="PNG")


def fly_all(args: argparse.Namespace, cases: tuple, fly: Callable, label: str) -> list:
    """fly((n, case, seed, max_slots)) for every size, case and seed on --workers processes, the
    largest swarms first, so the slowest runs do not come last on an otherwise idle pool."""
    tasks = [
        (n, case, seed, args.max_slots)
        for n in sorted(args.sizes, reverse=True)
        for case, _ in cases
        for seed in range(args.seeds)
    ]
    with TrialRunner(args.workers) as runner:
        return runner.map(fly, tasks, f"{label}, {len(tasks)} runs")


def plot_if_asked(args: argparse.Namespace, plot: Callable, flights: list) -> None:
    """plot(flights, max_slots, path) into the --plot PNG, if one is asked for."""
    if args.plot:
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        plot(flights, args.max_slots, args.plot)
        print(f"wrote {args.plot}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_swarm_options(parser)
    args = parse_args(parser, FULL, QUICK)
    flights = fly_all(args, CASES, fly, "leader trees")
    print(format_table(HEADERS, rows_of(flights, args.sizes)))
    plot_if_asked(args, plot, flights)


if __name__ == "__main__":
    main()
