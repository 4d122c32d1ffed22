"""Options shared by several subcommands, and their parsing into domain objects."""

from __future__ import annotations

import argparse
import math

import numpy as np

from gcs import formations
from gcs.errors import FormationError
from gcs.plan import MODES
from gcs.positions import load_positions, random_start
from vehicle_sim.batch import SimParams
from vehicle_sim.params import RuleParams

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
    parser.add_argument("--mode", choices=MODES, default="center")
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


def add_rule_options(parser: argparse.ArgumentParser) -> None:
    """The follower rule's parameters; defaults are the paper's."""
    rule = RuleParams()
    group = parser.add_argument_group("follower rule and sensing (defaults: the paper's)")
    group.add_argument("--radius", type=float, default=rule.radius, help="R of the disc R_m")
    group.add_argument("--rings", type=int, default=rule.rings, help="n_r (b = log2 n_r bits)")
    group.add_argument("--bits", type=float, help="b: sets rings = round(2^b)")
    group.add_argument("--sectors", type=int, default=rule.sectors, help="n_theta")
    group.add_argument("--u-max", type=float, default=rule.u_max, help="largest step per slot")
    group.add_argument("--safety", type=float, default=rule.safety, help="safety distance")
    group.add_argument("--measurements", type=int, default=rule.measurements, help="n samples")
    group.add_argument("--sigma", type=float, default=rule.sigma, help="range noise std")
    group.add_argument("--bearing-sigma", type=float, default=rule.bearing_sigma)
    group.add_argument("--l0", type=float, default=rule.l0, help="prior radius of the bound")
    group.add_argument(
        "--latch", action="store_true", help="stop for good in the innermost ring (eq 12 literally)"
    )


def add_sim_options(parser: argparse.ArgumentParser) -> None:
    """The rule's parameters and how a phase is judged: collisions and the slot limit."""
    add_rule_options(parser)
    sim = SimParams()
    group = parser.add_argument_group("phases")
    group.add_argument("--collision-distance", type=float, default=sim.collision_distance)
    group.add_argument("--max-slots", type=int, default=sim.max_slots)


def rule_params(args: argparse.Namespace) -> RuleParams:
    """The RuleParams the rule options describe (FormationError on nonsense)."""
    return RuleParams(
        radius=args.radius,
        rings=args.rings if args.bits is None else round(2**args.bits),
        sectors=args.sectors,
        u_max=args.u_max,
        safety=args.safety,
        measurements=args.measurements,
        sigma=args.sigma,
        bearing_sigma=args.bearing_sigma,
        l0=args.l0,
        latch=args.latch,
    )


def sim_params(args: argparse.Namespace) -> SimParams:
    """The SimParams the options of `add_sim_options` describe (FormationError on nonsense)."""
    return SimParams(rule_params(args), args.collision_distance, args.max_slots)
