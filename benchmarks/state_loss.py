"""Safety under lost states, measured in the batch simulator: the paper's scenario (square with a
leader, circle, triangle, circle around the far center; vehicle_sim.paper) from random starts,
with each state relayed to a vehicle lost with probability P (SimParams.state_loss), at 0, 10,
20 and 30%. Prints collisions, the minimum separation, the reached fraction, slots and the
practical / estimated cost per loss, each compared with 0% loss measured in the same run.
Run: python benchmarks/state_loss.py [--trials 1000] [--losses 0,0.1,0.2,0.3] [--stale-slots K]
[--tree star|paper] [--workers 2] [--plot PNG] [--quick]
"""

from __future__ import annotations

import argparse
import time
from typing import TextIO

import numpy as np
from quick import parse_args

from gcs.evaluation.batch_simulator import simulate_scenario
from gcs.evaluation.report import SimParams
from gcs.experiments.running import TrialRunner, trial_seeds
from gcs.output.tables import format_table
from gcs.planning.formations import TREES, Tree
from gcs.planning.scenario import PAPER
from vehicle_sim import paper
from vehicle_sim.params import RuleParams

FULL = {"trials": 1000}
QUICK = {"trials": 2}
LOSSES = (0.0, 0.1, 0.2, 0.3)
COLUMNS = {
    "loss": "loss",
    "trials": "trials",
    "collisions": "collisions",
    "trials_with_one": "trials with one",
    "min_separation": "min separation",
    "reached": "reached",
    "mean_slots": "mean slots",
    "slots_vs_0": "slots vs 0%",
    "practical_over_estimated": "practical/estimated",
    "cost_vs_0": "cost vs 0%",
}
"""The rows' keys and the table's headers."""


def trial(task: tuple[float, int, Tree, int]) -> tuple:
    """One paper scenario at this loss: collisions, min separation, reached, slots, costs."""
    loss, stale_slots, tree, seed = task
    params = SimParams(RuleParams(stale_slots=stale_slots), state_loss=loss)
    start = paper.random_start(PAPER.vehicles, seed)
    reports = [run.report for run in simulate_scenario(start, PAPER.with_tree(tree), params, seed)]
    return (
        sum(r.collisions for r in reports),
        min(r.min_separation for r in reports),
        all(r.reached for r in reports),
        sum(r.slots for r in reports),
        sum(r.practical_cost for r in reports),
        sum(r.estimated_cost for r in reports),
    )


def state_loss_rows(
    losses=LOSSES,
    trials: int = FULL["trials"],
    seed: int = 0,
    progress: TextIO | None = None,
    workers: int = 2,
    stale_slots: int = RuleParams().stale_slots,
    tree: Tree = Tree.STAR,
) -> list[dict]:
    """One row per loss (keys: COLUMNS), the same starts and seeds at every loss; slots and cost
    are compared with 0% loss, run first if `losses` lacks it. Progress lines go to `progress`
    (default stderr), one per tenth of each loss's trials."""
    losses = sorted({0.0, *losses})
    seeds = [trial_seeds(seed, t)[0] for t in range(trials)]
    measured = {}
    with TrialRunner(workers, progress) as runner:
        for loss in losses:
            tasks = [(loss, stale_slots, tree, s) for s in seeds]
            results = runner.map(trial, tasks, f"state loss {loss:.0%}")
            measured[loss] = np.array(results, dtype=float).T
    base_slots, base_cost = measured[0.0][3].mean(), measured[0.0][4].mean()
    rows = []
    for loss, (collisions, separation, reached, slots, practical, estimated) in measured.items():
        rows.append(
            {
                "loss": loss,
                "trials": trials,
                "collisions": int(collisions.sum()),
                "trials_with_one": int((collisions > 0).sum()),
                "min_separation": float(separation.min()),
                "reached": float(reached.mean()),
                "mean_slots": float(slots.mean()),
                "slots_vs_0": float(slots.mean() / base_slots),
                "practical_over_estimated": float((practical / estimated).mean()),
                "cost_vs_0": float(practical.mean() / base_cost),
            }
        )
    return rows


def plot(rows: list[dict], path: str) -> None:
    """Minimum separation and mean slots against the loss."""
    from gcs.output.plots import plt, save

    figure, (left, right) = plt.subplots(1, 2, figsize=(9, 3.5))
    losses = [100 * row["loss"] for row in rows]
    left.plot(losses, [row["min_separation"] for row in rows], "o-")
    left.axhline(SimParams().collision_distance, color="red", linestyle=":", label="collision")
    left.axhline(RuleParams().safety, color="grey", linestyle="--", label="safety distance")
    left.set(xlabel="state loss (%)", ylabel="minimum separation (m)", ylim=(0, None))
    left.legend()
    right.plot(losses, [row["mean_slots"] for row in rows], "o-")
    right.set(xlabel="state loss (%)", ylabel="mean slots (paper scenario)", ylim=(0, None))
    figure.suptitle(f"batch simulator, {rows[0]['trials']} trials per loss")
    save(figure, path)


def losses_option(text: str) -> tuple[float, ...]:
    """A --losses value: probabilities in [0, 1), comma-separated."""
    try:
        values = tuple(float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected P,P,..., got {text!r}") from None
    if not all(0 <= value < 1 for value in values):
        raise argparse.ArgumentTypeError(f"every loss must be in [0, 1), got {text!r}")
    return values


def arguments() -> argparse.Namespace:
    """The command line (benchmarks/quick.py: --quick)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--trials", type=int, help=f"per loss (default {FULL['trials']})")
    parser.add_argument("--losses", type=losses_option, default=LOSSES, metavar="P,P,...")
    parser.add_argument("--stale-slots", type=int, default=RuleParams().stale_slots)
    parser.add_argument("--tree", choices=TREES, default=Tree.STAR, help="leader mode's tree")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--plot", metavar="PNG", help="minimum separation and slots by loss")
    return parse_args(parser, FULL, QUICK)


def main() -> None:
    args = arguments()
    started = time.perf_counter()
    rows = state_loss_rows(
        args.losses, args.trials, args.seed, None, args.workers, args.stale_slots, args.tree
    )
    shown = [{**row, "loss": f"{row['loss']:.0%}"} for row in rows]
    print(format_table(list(COLUMNS.values()), [[row[key] for key in COLUMNS] for row in shown]))
    params = SimParams()
    print(
        f"paper scenario, {PAPER.vehicles} vehicles, {args.tree} tree; stale slots "
        f"{args.stale_slots}; collision "
        f"distance {params.collision_distance} m, safety distance {params.rule.safety} m; wall "
        f"time {time.perf_counter() - started:.1f} s"
    )
    if args.plot:
        plot(rows, args.plot)


if __name__ == "__main__":
    main()
