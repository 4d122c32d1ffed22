"""Bound evaluation speed: what one point of a figure costs, by function, over sigma from 0.01 to
2 at figure 12's n = 10, b = log2 200, l0 = 120, one call a point and one call for all points;
theorem1 (closed form) is the baseline, measured in the same run.

Goal: corrected_bound under 10 ms a point (the numerical I(W;Xbar) in it), so that an
experiment's sweep of a few hundred points takes seconds.
Run: python benchmarks/bounds.py [--points N] [--repeats R] [--quick]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
from quick import parse_args

from gcs.evaluation import bounds
from gcs.output.tables import format_table

N, B, L0 = 10, math.log2(200), 120.0
GOAL_MS = 10.0
FULL = {"points": 200, "repeats": 5}
QUICK = {"points": 10, "repeats": 1}
FUNCTIONS = {
    "theorem1": lambda sigma: bounds.theorem1(N, sigma, B, L0),
    "mutual_information_sample_mean": lambda sigma: bounds.mutual_information_sample_mean(
        N, sigma, L0
    ),
    "corrected_bound": lambda sigma: bounds.corrected_bound(N, sigma, B, L0),
}


def per_point_ms(function, sigmas: np.ndarray, repeats: int) -> tuple[float, float]:
    """The fastest of `repeats` passes, per point: one call a point, and one call for all."""
    each = every = math.inf
    for _ in range(repeats):
        began = time.perf_counter()
        for sigma in sigmas:
            function(float(sigma))
        each = min(each, time.perf_counter() - began)
        began = time.perf_counter()
        function(sigmas)
        every = min(every, time.perf_counter() - began)
    return 1e3 * each / len(sigmas), 1e3 * every / len(sigmas)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--points", type=int)
    parser.add_argument("--repeats", type=int)
    args = parse_args(parser, FULL, QUICK)
    sigmas = np.linspace(0.01, 2.0, args.points)
    times = {name: per_point_ms(f, sigmas, args.repeats) for name, f in FUNCTIONS.items()}
    baseline = times["theorem1"][0]
    rows = [[name, each, each / baseline, every] for name, (each, every) in times.items()]
    headers = ["function", "per point (ms)", "x theorem1", "array, per point (ms)"]
    print(format_table(headers, rows))
    corrected = times["corrected_bound"][0]
    verdict = "met" if corrected < GOAL_MS else "NOT met"
    print(f"goal: corrected_bound under {GOAL_MS:g} ms a point: {verdict} ({corrected:.3g} ms)")


if __name__ == "__main__":
    main()
