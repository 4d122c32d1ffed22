"""The `--quick` option every benchmark has: the same code on tiny sizes, so that a test can run
the script in seconds and catch breakage; its numbers are not a measurement."""

from __future__ import annotations

import argparse


def parse_args(parser: argparse.ArgumentParser, full: dict, quick: dict) -> argparse.Namespace:
    """The command line with `--quick` added: options not given take `quick`'s values with it,
    `full`'s without."""
    parser.add_argument(
        "--quick", action="store_true", help="tiny sizes: a check that the script runs"
    )
    chosen = quick if parser.parse_known_args()[0].quick else full
    parser.set_defaults(**chosen)
    return parser.parse_args()
