"""`formation experiment NAME`: reproduce one of the paper's experiments (section VIII), or all.

Writes PNG figures, the raw data as CSV and a Markdown summary into the output directory
(default out/experiments/NAME; with `all`, one subdirectory per experiment).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from gcs.experiments import EXPERIMENTS
from gcs.experiments.output import prepare, write_outputs
from gcs.experiments.running import Config, TrialRunner
from protocol.errors import FormationError

DEFAULT_ROOT = Path("out/experiments")


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "experiment", help="reproduce the paper's experiments (figures, CSV, summary)"
    )
    parser.add_argument("name", choices=(*EXPERIMENTS, "all"), help="which experiment")
    parser.add_argument(
        "--trials",
        type=int,
        metavar="T",
        help="trials per case (cost-comparison, default 200) or per point (bias, default 20)",
    )
    parser.add_argument("--seed", type=int, default=0, metavar="K", help="base seed (default 0)")
    parser.add_argument(
        "--out", metavar="DIR", help=f"output directory (default {DEFAULT_ROOT}/NAME)"
    )
    parser.add_argument(
        "--quick", action="store_true", help="fewer trials and points (a check, not the paper)"
    )
    parser.add_argument(
        "--resense",
        action="store_true",
        help="bias: run the sweeps with the project's re-sensing stop rule, not the paper's",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=os.cpu_count() or 1,
        metavar="W",
        help="processes for the trials (default: one per core)",
    )
    return parser


def config_from(args: argparse.Namespace) -> Config:
    """The run's settings, or a FormationError for nonsense."""
    if args.trials is not None:
        if args.name == "illustration":
            raise FormationError("the illustration is one scenario; --trials does not apply")
        if args.trials < 1:
            raise FormationError(f"--trials must be at least 1, got {args.trials}")
    if args.seed < 0:
        raise FormationError(f"--seed must be >= 0, got {args.seed}")
    if args.workers < 1:
        raise FormationError(f"--workers must be at least 1, got {args.workers}")
    return Config(args.seed, args.trials, args.quick, args.resense)


def run(args: argparse.Namespace) -> int:
    config = config_from(args)
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    if args.name == "all":
        root = Path(args.out) if args.out else DEFAULT_ROOT
        directories = {name: root / name for name in names}
    else:
        directories = {args.name: Path(args.out) if args.out else DEFAULT_ROOT / args.name}
    from gcs.experiments.figures import DRAW

    with TrialRunner(args.workers) as runner:
        for name in names:
            started = time.monotonic()
            directory = prepare(directories[name])
            experiment = EXPERIMENTS[name]
            result = experiment.compute(config, runner)
            tables, summary = experiment.tables(result), experiment.summary(result)
            written = write_outputs(directory, tables, summary) + DRAW[name](result, directory)
            elapsed = time.monotonic() - started
            print(f"{name}: {len(written)} files in {directory} ({elapsed:.1f} s)", file=sys.stderr)
            print(directory / "summary.md")
    return 0
