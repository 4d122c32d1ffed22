"""Options shared by several subcommands, and their parsing into domain objects."""

from __future__ import annotations

import argparse
import math

import numpy as np

from gcs import formations
from gcs.errors import FormationError
from gcs.positions import load_positions, random_start

PAPER_AREA = 28800.0
PAPER_VEHICLES = 15


def point(text: str) -> np.ndarray:
    """An "X,Y" option value as a finite 2-vector."""
    try:
        x, y = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"coordinates must be finite, got {text!r}")
    return np.array([x, y])


def add_formation_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--formation",
        default="square",
        metavar="SHAPE|FILE",
        help=f"one of {', '.join(formations.SHAPES)}, or a JSON/CSV file of slots",
    )
    parser.add_argument(
        "--vehicles", type=int, metavar="N", help=f"number of vehicles (default {PAPER_VEHICLES})"
    )
    parser.add_argument("--area", type=float, default=PAPER_AREA, metavar="S")
    parser.add_argument("--mode", choices=("leader", "center"), default="center")
    parser.add_argument("--center", type=point, metavar="X,Y", help="operator's center")
    parser.add_argument("--leader", type=int, metavar="I", help="operator's leader (robot index)")
    parser.add_argument("--seed", type=int, default=0, metavar="K")
    parser.add_argument("--positions", metavar="FILE", help="start positions (JSON/CSV x,y)")


def formation_and_start(args: argparse.Namespace) -> tuple[formations.Formation, np.ndarray]:
    """The formation and the start positions the options describe."""
    if args.positions:
        start = load_positions(args.positions)
        if args.vehicles is not None and args.vehicles != len(start):
            raise FormationError(
                f"--vehicles {args.vehicles} but {args.positions} has {len(start)} positions"
            )
        n = len(start)
    else:
        n = PAPER_VEHICLES if args.vehicles is None else args.vehicles
        if n < 1:
            raise FormationError(f"--vehicles must be at least 1, got {n}")
        start = random_start(n, args.seed)
    return formations.make(args.formation, n, args.area), start
