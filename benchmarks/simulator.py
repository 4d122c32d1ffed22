"""Batch simulator speed: slots per second by swarm size, and 200 paper trials' wall time.

Swarms keep the paper's density: n vehicles from a random start in a square of side
300*sqrt(n/15) to a circle of area 28800*n/15 around the system center.
Run: python benchmarks/simulator.py [--workers 2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from gcs import formations
from gcs.batch_simulator import SlotState, simulate_conversion, step
from gcs.experiments.running import TrialRunner
from gcs.orders import orders_for
from gcs.plan import form_phase
from gcs.report import PhaseTally, SimParams
from gcs.tables import format_table
from vehicle_sim.paper import random_start

SIZES = (15, 100, 1000)
SLOTS = 100


def slots_per_second(n: int) -> float:
    """Time SLOTS slots of an n-vehicle swarm converging to a circle."""
    scale = np.sqrt(n / 15)
    start = random_start(n, 0, side=300 * scale)
    formation = formations.circle(n, 28800 * n / 15)
    orders = orders_for(form_phase(start, formation, "center"), formation, start)
    state = SlotState(start.copy(), PhaseTally.start(n))
    params = SimParams()
    began = time.perf_counter()
    for slot in range(SLOTS):
        step(state, orders, slot, 0, params)
    return SLOTS / (time.perf_counter() - began)


def square_trial(seed: int) -> bool:
    formation = formations.square(15, 28800.0)
    (run,) = simulate_conversion(random_start(15, seed), formation, "leader", seed=seed)
    return run.report.reached


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    rows = [[n, slots_per_second(n)] for n in SIZES]
    print(format_table(["vehicles", "slots/s"], rows))
    began = time.perf_counter()
    with TrialRunner(args.workers) as runner:
        reached = runner.map(square_trial, range(200), "200 trials")
    wall = time.perf_counter() - began
    print(f"200 trials, 15-vehicle square with a leader, {args.workers} workers: {wall:.1f} s")
    print(f"reached: {sum(reached)}/200")


if __name__ == "__main__":
    main()
