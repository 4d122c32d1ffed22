"""`formation experiment NAME`: reproduce one of the paper's experiments (section VIII), or all,
or sweep the batch simulator over a grid of options.

Writes PNG figures, the raw data as CSV and a Markdown summary into the output directory
(default out/experiments/NAME; with `all`, one subdirectory per experiment). The trials run in
this process, on local processes, or on a Dask cluster (`--cluster`).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from gcs.experiments import EXPERIMENTS, sweep
from gcs.experiments.grid import EXAMPLE, Grid, grid_of, options
from gcs.experiments.output import prepare, write_outputs
from gcs.experiments.running import Config, TrialRunner
from gcs.options import add_formation_option, add_mode_option
from protocol.errors import InputError
from vehicle_sim.options import add_seed_option

DEFAULT_ROOT = Path("out/experiments")
SWEEP_ONLY = ("vary", "formation", "mode")


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "experiment", help="reproduce the paper's experiments, or sweep any option"
    )
    parser.add_argument("name", choices=(*EXPERIMENTS, "all", "sweep"), help="which experiment")
    parser.add_argument(
        "--trials",
        type=int,
        metavar="T",
        help="trials per case (cost-comparison, default 200) or per point (bias, default 20; "
        f"sweep, default {sweep.FULL_TRIALS})",
    )
    add_seed_option(parser, "base seed (default 0)")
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
        metavar="W",
        help="local processes for the trials (default: one per core)",
    )
    parser.add_argument(
        "--cluster",
        metavar="tcp://HOST:PORT",
        help="run the trials on the Dask cluster whose scheduler is at this address",
    )
    group = parser.add_argument_group("sweep")
    group.add_argument(
        "--vary",
        action="append",
        metavar="NAME=VALUES",
        help=f"an option and its values, a list or FIRST:LAST:COUNT ({EXAMPLE}); NAME is one of "
        f"{', '.join(options())}",
    )
    add_formation_option(group, None, "the formation (default square)")
    add_mode_option(group, None, "the mode (default center)")
    return parser


def config_from(args: argparse.Namespace) -> Config:
    """The run's settings, or an InputError for nonsense."""
    if args.trials is not None:
        if args.name == "illustration":
            raise InputError("the illustration is one scenario; --trials does not apply")
        if args.trials < 1:
            raise InputError(f"--trials must be at least 1, got {args.trials}")
    if args.seed < 0:
        raise InputError(f"--seed must be >= 0, got {args.seed}")
    if args.workers is not None:
        if args.cluster is not None:
            raise InputError("--workers is for local runs; a --cluster has its own workers")
        if args.workers < 1:
            raise InputError(f"--workers must be at least 1, got {args.workers}")
    given = [f"--{name}" for name in SWEEP_ONLY if getattr(args, name) is not None]
    if args.name != "sweep" and given:
        raise InputError(f"{', '.join(given)}: for `formation experiment sweep` only")
    if args.name == "sweep" and args.resense:
        raise InputError("--resense is the bias experiment's; a sweep can vary latch=yes,no")
    return Config(args.seed, args.trials, args.quick, args.resense)


def grid_from(args: argparse.Namespace) -> Grid | None:
    """The sweep's grid (None for the other experiments), checked before anything runs."""
    if args.name != "sweep":
        return None
    fixed = {name: getattr(args, name) for name in ("formation", "mode")}
    return grid_of(args.vary or [], {k: v for k, v in fixed.items() if v is not None})


def compute(name: str, config: Config, runner: TrialRunner, grid: Grid | None):
    """One experiment's result."""
    if name == "sweep":
        return sweep.compute(grid, config, runner)
    return EXPERIMENTS[name].compute(config, runner)


def run(args: argparse.Namespace) -> int:
    config = config_from(args)
    grid = grid_from(args)
    names = list(EXPERIMENTS) if args.name == "all" else [args.name]
    if args.name == "all":
        root = Path(args.out) if args.out else DEFAULT_ROOT
        directories = {name: root / name for name in names}
    else:
        directories = {args.name: Path(args.out) if args.out else DEFAULT_ROOT / args.name}
    from gcs.experiments.figures import DRAW

    modules = {**EXPERIMENTS, "sweep": sweep}
    workers = args.workers or os.cpu_count() or 1
    with TrialRunner(workers, cluster=args.cluster) as runner:
        for name in names:
            started = time.monotonic()
            directory = prepare(directories[name])
            result = compute(name, config, runner, grid)
            tables, summary = modules[name].tables(result), modules[name].summary(result)
            written = write_outputs(directory, tables, summary) + DRAW[name](result, directory)
            elapsed = time.monotonic() - started
            print(f"{name}: {len(written)} files in {directory} ({elapsed:.1f} s)", file=sys.stderr)
            print(directory / "summary.md")
    return 0
