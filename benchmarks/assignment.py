"""Arrangement speed: leader mode over all candidates (ours vs the paper's n solves), center mode.

Instances keep the paper's density: n vehicles uniform in a square of side 300*sqrt(n/15),
formation area 28800*n/15 (the paper's 15 vehicles, 300 x 300 start, S = 28800).
Run: python benchmarks/assignment.py [--seed K]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gcs import formations
from gcs.assignment import assign_center, assign_leader
from gcs.tables import format_table

SIZES = (15, 100, 500, 1000, 2000)
PAPER_METHOD_LIMIT = 500
LEADER_LIMIT = 1000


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


def measure(n: int, seed: int) -> list:
    rng = np.random.default_rng(seed)
    scale = np.sqrt(n / 15)
    positions = rng.uniform(0, 300 * scale, (n, 2))
    formation = formations.square(n, 28800 * n / 15)
    repeats = 5 if n <= 100 else 1
    center_s, _ = best_time(lambda: assign_center(positions, formation), repeats)
    if n > LEADER_LIMIT:
        return [n, "-", "-", "-", center_s]
    ours_s, ours = best_time(lambda: assign_leader(positions, formation), repeats)
    if n > PAPER_METHOD_LIMIT:
        return [n, ours_s, "skipped", "-", center_s]
    paper_s, paper = best_time(lambda: papers_method(positions, formation), 1)
    assert abs(paper.cost - ours.cost) <= 1e-9 * paper.cost, "methods disagree"
    return [n, ours_s, paper_s, paper_s / ours_s, center_s]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rows = []
    for n in SIZES:
        print(f"n = {n} ...", flush=True)
        rows.append(measure(n, args.seed))
    headers = ["n", "leader ours (s)", "leader paper (s)", "ratio", "center (s)"]
    print(format_table(headers, rows))
    print(f"paper's method skipped above n = {PAPER_METHOD_LIMIT} (n separate solves);")
    print(f"leader mode not run above n = {LEADER_LIMIT}.")


if __name__ == "__main__":
    main()
