"""`formation simulate`: one simulated conversion from random start positions, in-process."""

from __future__ import annotations

import argparse
import json

from gcs.evaluation.batch_simulator import simulate_conversion
from gcs.evaluation.report import REPORT_NAMES, conversion_figures
from gcs.options import (
    add_conversion_options,
    add_scene_options,
    add_sim_options,
    formation_and_start,
    sim_params,
)
from gcs.output.tables import format_table


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("simulate", help="simulate one conversion in-process")
    add_scene_options(parser)
    add_conversion_options(parser)
    add_sim_options(parser)
    parser.add_argument("--json", action="store_true", help="print the report as one JSON object")
    parser.add_argument("--plot", metavar="PNG", help="draw trajectories, slots and goals")
    return parser


def run(args: argparse.Namespace) -> int:
    formation, start = formation_and_start(args)
    params = sim_params(args)
    runs = simulate_conversion(
        start,
        formation,
        args.mode,
        args.center,
        args.leader,
        args.d0,
        params,
        args.seed,
        tree=args.tree,
    )
    reports = [run.report for run in runs]
    if args.json:
        print(json.dumps(conversion_figures(reports) | {"phases": [r.as_dict() for r in reports]}))
    else:
        rows = [[r.name] + [getattr(r, f) for f in REPORT_NAMES] for r in reports]
        print(format_table(["phase", *REPORT_NAMES], rows))
    if args.plot:
        from gcs.output.plots import plot_runs

        plot_runs(start, runs, args.plot)
    return 0
