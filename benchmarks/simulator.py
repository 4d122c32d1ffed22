"""Batch simulator speed: slots per second by swarm size, and 200 paper trials' wall time.

Swarms keep the paper's density (vehicle_sim.paper): n vehicles from a random start in a square of
side paper.start_side_for(n) to a circle of area paper.area_for(n) around the system center.
Run: python benchmarks/simulator.py [--workers 2] [--quick]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

from quick import parse_args

from gcs.evaluation.batch_simulator import SlotState, simulate_conversion, step
from gcs.evaluation.report import PhaseTally, SimParams
from gcs.experiments.running import TrialRunner
from gcs.output.tables import format_table
from gcs.planning import formations
from gcs.planning.modes import Mode, PhaseKind
from gcs.planning.orders import orders_for
from gcs.planning.plan import form_phase
from vehicle_sim import paper


@dataclass(frozen=True)
class Sizes:
    """The swarm sizes timed, the slots timed at each, and the paper trials run."""

    ns: tuple[int, ...]
    slots: int
    trials: int


FULL = Sizes((15, 100, 1000), slots=100, trials=200)
QUICK = Sizes((15, 60), slots=10, trials=4)
"""Tiny sizes: a check that the script runs, not a measurement."""


def slots_per_second(n: int, slots: int) -> float:
    """Time `slots` slots of an n-vehicle swarm converging to a circle."""
    start = paper.random_start(n, 0, side=paper.start_side_for(n))
    formation = formations.circle(n, paper.area_for(n))
    orders = orders_for(form_phase(start, formation, PhaseKind.CENTER), formation, start)
    state = SlotState(start.copy(), PhaseTally.start(n))
    params = SimParams()
    began = time.perf_counter()
    for slot in range(slots):
        step(state, orders, slot, 0, params)
    return slots / (time.perf_counter() - began)


def square_trial(seed: int) -> bool:
    formation = formations.square(paper.VEHICLES, paper.AREA)
    (run,) = simulate_conversion(
        paper.random_start(paper.VEHICLES, seed), formation, Mode.LEADER, seed=seed
    )
    return run.report.reached


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--workers", type=int, default=2)
    args = parse_args(parser, {"sizes": FULL}, {"sizes": QUICK})
    sizes = args.sizes
    rows = [[n, slots_per_second(n, sizes.slots)] for n in sizes.ns]
    print(format_table(["vehicles", "slots/s"], rows))
    began = time.perf_counter()
    with TrialRunner(args.workers) as runner:
        reached = runner.map(square_trial, range(sizes.trials), f"{sizes.trials} trials")
    wall = time.perf_counter() - began
    print(
        f"{sizes.trials} trials, {paper.VEHICLES}-vehicle square with a leader, "
        f"{args.workers} workers: {wall:.1f} s"
    )
    print(f"reached: {sum(reached)}/{sizes.trials}")


if __name__ == "__main__":
    main()
