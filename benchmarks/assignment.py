"""Arrangement speed: leader mode over all candidates (ours: one solve; the paper's: n solves),
and center mode in the same run.

Instances keep the paper's density (vehicle_sim.paper): n vehicles uniform in a square of side
paper.start_side_for(n), formation area paper.area_for(n).
Run: python benchmarks/assignment.py [--seed K] [--quick]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import numpy as np
from quick import parse_args

from gcs.output.tables import format_table
from gcs.planning import formations
from gcs.planning.assignment import assign_center, assign_leader
from vehicle_sim import paper


@dataclass(frozen=True)
class Sizes:
    """The swarm sizes, and the largest n the paper's method is run at."""

    ns: tuple[int, ...]
    paper_method_limit: int


FULL = Sizes((15, 100, 500, 1000, 2000), paper_method_limit=500)
QUICK = Sizes((15, 30, 60), paper_method_limit=15)
"""Every column's case on tiny swarms: a check that the script runs, not a measurement."""


def best_time(function, repeats: int) -> tuple[float, object]:
    """The fastest of `repeats` calls, and the last result."""
    best, result = np.inf, None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def papers_method(positions, formation):
    """Section III: one Hungarian solve per candidate leader, keep the cheapest."""
    return min(
        (assign_leader(positions, formation, leader=i) for i in range(len(positions))),
        key=lambda arrangement: arrangement.cost,
    )


def measure(n: int, seed: int, sizes: Sizes) -> list:
    rng = np.random.default_rng(seed)
    positions = rng.uniform(0, paper.start_side_for(n), (n, 2))
    formation = formations.square(n, paper.area_for(n))
    repeats = 5 if n <= 100 else 1
    center_s, _ = best_time(lambda: assign_center(positions, formation), repeats)
    ours_s, ours = best_time(lambda: assign_leader(positions, formation), repeats)
    row = [n, ours_s, center_s, ours_s / center_s]
    if n > sizes.paper_method_limit:
        return [*row, "skipped", "-"]
    paper_s, theirs = best_time(lambda: papers_method(positions, formation), 1)
    assert abs(theirs.cost - ours.cost) <= 1e-9 * theirs.cost, "methods disagree"
    return [*row, paper_s, paper_s / ours_s]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    args = parse_args(parser, {"sizes": FULL}, {"sizes": QUICK})
    sizes = args.sizes
    rows = []
    for n in sizes.ns:
        print(f"n = {n} ...", flush=True)
        rows.append(measure(n, args.seed, sizes))
    headers = [
        "n",
        "leader ours (s)",
        "center (s)",
        "ours / center",
        "leader paper (s)",
        "paper / ours",
    ]
    print(format_table(headers, rows))
    print(f"paper's method skipped above n = {sizes.paper_method_limit} (n separate solves).")


if __name__ == "__main__":
    main()
