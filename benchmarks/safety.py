"""Safety of the follower rule, measured: random trials at the paper's defaults.

Square with a leader and circle with a center, the paper's vehicles, start square and area S
(vehicle_sim.paper) from random starts, R = 300, b = 7, sigma = 1, bearing noise 0.05. Prints
collisions, the minimum separation, the reached fraction and the practical / estimated cost ratio
per case.
Run: python benchmarks/safety.py [--trials 1000] [--workers 2] [--quick]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from quick import parse_args

from gcs.evaluation.batch_simulator import simulate_conversion
from gcs.evaluation.report import SimParams
from gcs.experiments.running import TrialRunner
from gcs.output.tables import format_table
from gcs.planning import formations
from gcs.planning.modes import Mode
from vehicle_sim import paper

CASES = {
    "square (leader)": ("square", Mode.LEADER),
    "circle (center)": ("circle", Mode.CENTER),
}
FULL = {"trials": 1000}
QUICK = {"trials": 3}


def trial(task: tuple[str, int]) -> tuple:
    case, seed = task
    shape, mode = CASES[case]
    formation = formations.make(shape, paper.VEHICLES, paper.AREA)
    (run,) = simulate_conversion(
        paper.random_start(paper.VEHICLES, seed), formation, mode, seed=seed
    )
    r = run.report
    return r.collisions, r.min_separation, r.reached, r.practical_cost / r.estimated_cost, r.slots


def arguments() -> argparse.Namespace:
    """The command line (benchmarks/quick.py: --quick)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, help=f"per case (default {FULL['trials']})")
    parser.add_argument("--workers", type=int, default=2)
    return parse_args(parser, FULL, QUICK)


def main() -> None:
    args = arguments()
    rows = []
    started = time.perf_counter()
    with TrialRunner(args.workers) as runner:
        for case in CASES:
            tasks = [(case, seed) for seed in range(args.trials)]
            results = runner.map(trial, tasks, case)
            collisions, separation, reached, ratio, slots = np.array(results, dtype=float).T
            rows.append(
                [
                    case,
                    args.trials,
                    int(collisions.sum()),
                    int((collisions > 0).sum()),
                    float(separation.min()),
                    float(reached.mean()),
                    float(ratio.mean()),
                    float(ratio.max()),
                    float(slots.mean()),
                ]
            )
    headers = [
        "case",
        "trials",
        "collisions",
        "trials with one",
        "min separation",
        "reached",
        "practical/estimated",
        "worst ratio",
        "mean slots",
    ]
    print(format_table(headers, rows))
    params = SimParams()
    print(
        f"collision distance {params.collision_distance} m, safety distance "
        f"{params.rule.safety} m; wall time {time.perf_counter() - started:.1f} s"
    )


if __name__ == "__main__":
    main()
