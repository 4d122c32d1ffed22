"""Options shared by several subcommands, and their parsing into domain objects."""

from __future__ import annotations

import argparse

import numpy as np

from gcs.evaluation.report import SimParams
from gcs.planning import formations
from gcs.planning.modes import MODES, Mode
from gcs.planning.positions import load_positions
from protocol.errors import FormationError
from vehicle_sim import paper
from vehicle_sim.options import add_rule_options, point, rule_params


def add_formation_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--formation",
        default="square",
        metavar="SHAPE|FILE",
        help=f"one of {', '.join(formations.SHAPES)}, or a JSON/CSV file of slots",
    )
    parser.add_argument(
        "--vehicles", type=int, metavar="N", help=f"number of vehicles (default {paper.VEHICLES})"
    )
    add_area_option(parser)
    parser.add_argument("--mode", choices=MODES, default=Mode.CENTER)
    parser.add_argument("--center", type=point, metavar="X,Y", help="operator's center")
    parser.add_argument("--leader", type=int, metavar="I", help="operator's leader (robot index)")
    parser.add_argument("--seed", type=int, default=0, metavar="K")
    parser.add_argument("--positions", metavar="FILE", help="start positions (JSON/CSV x,y)")


def add_area_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--area",
        type=float,
        metavar="S",
        help="formation area in m² (default: the paper's density, "
        f"{paper.AREA_PER_VEHICLE:g} m² per vehicle)",
    )


def area_of(args: argparse.Namespace, n: int) -> float:
    """The --area given, else the paper's density for n vehicles."""
    return paper.area_for(n) if args.area is None else args.area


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
        n = paper.VEHICLES if args.vehicles is None else args.vehicles
        if n < 1:
            raise FormationError(f"--vehicles must be at least 1, got {n}")
        start = paper.random_start(n, args.seed, side=paper.start_side_for(n))
    return formations.make(args.formation, n, area_of(args, n)), start


def add_sim_options(parser: argparse.ArgumentParser, batch: bool = True) -> None:
    """The rule's parameters and how a phase is judged: collisions and the slot limit; with
    batch, the batch simulator's state loss (a ground station's losses are its link's)."""
    add_rule_options(parser)
    sim = SimParams()
    group = parser.add_argument_group("phases")
    group.add_argument("--collision-distance", type=float, default=sim.collision_distance)
    group.add_argument("--max-slots", type=int, default=sim.max_slots)
    if not batch:
        return
    group.add_argument(
        "--state-loss",
        type=float,
        default=sim.state_loss,
        metavar="P",
        help="probability that a state relayed to a vehicle is lost, in [0, 1) (batch simulator)",
    )


def sim_params(args: argparse.Namespace) -> SimParams:
    """The SimParams the options of `add_sim_options` describe (FormationError on nonsense)."""
    state_loss = getattr(args, "state_loss", SimParams.state_loss)
    return SimParams(
        rule_params(args), args.collision_distance, args.max_slots, state_loss=state_loss
    )
