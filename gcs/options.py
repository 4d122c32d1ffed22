"""The ground station's options, each declared once, and what they describe: a conversion (its
formation, the operator's mode, center or leader, d0 and tree), the scene it starts from (the
vehicles, their area and start) and how a phase is judged. The options a station shares with its
vehicles (the swarm's size, seed, rule, clocks) are declared in `vehicle_sim.options`.

The commands and the experiments' sweep grid take their options from here."""

from __future__ import annotations

import argparse

import numpy as np

from gcs.evaluation.report import SimParams
from gcs.planning import formations
from gcs.planning.assignment import check_plannable
from gcs.planning.formations import TREES, Tree
from gcs.planning.modes import MODES, Mode
from gcs.planning.positions import load_positions
from protocol.errors import InputError
from vehicle_sim import paper
from vehicle_sim.options import (
    add_rule_options,
    add_seed_option,
    add_size_option,
    point,
    rule_params,
    size_at_least,
)
from vehicle_sim.params import RuleParams

SHAPE_OR_FILE = f"one of {', '.join(formations.SHAPES)}, or a JSON/CSV file of slots"


def add_formation_option(
    parser: argparse._ActionsContainer, default: str | None, what: str
) -> None:
    """--formation SHAPE|FILE (`what`: the help)."""
    parser.add_argument("--formation", default=default, metavar="SHAPE|FILE", help=what)


def add_mode_option(parser: argparse._ActionsContainer, default: Mode | None, what: str) -> None:
    """--mode, one of MODES (`what`: the help)."""
    parser.add_argument("--mode", choices=MODES, default=default, help=what)


def add_operator_options(parser: argparse.ArgumentParser, given: str = "") -> None:
    """The operator's --mode and its --center or --leader (`given`: the helps' prefix)."""
    add_mode_option(parser, Mode.CENTER, f"{given}the operator's mode (default center)")
    parser.add_argument("--center", type=point, metavar="X,Y", help=f"{given}the operator's center")
    parser.add_argument(
        "--leader", type=int, metavar="I", help=f"{given}the operator's leader (robot index)"
    )


def add_d0_option(parser: argparse.ArgumentParser, given: str = "") -> None:
    """--d0, the approach threshold (`given`: the help's prefix)."""
    parser.add_argument(
        "--d0", type=float, help=f"{given}approach threshold for a far center (eq 67)"
    )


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


def add_scene_options(parser: argparse.ArgumentParser) -> None:
    """A conversion from a start (`formation plan`, `simulate`, a sweep's point): the formation,
    the vehicles, their area, the operator's mode, the seed of their start, or the start itself."""
    add_formation_option(parser, "square", SHAPE_OR_FILE)
    add_size_option(parser, None, f"number of vehicles (default {paper.VEHICLES})")
    add_area_option(parser)
    add_operator_options(parser)
    add_seed_option(parser)
    parser.add_argument("--positions", metavar="FILE", help="start positions (JSON/CSV x,y)")


def formation_and_start(args: argparse.Namespace) -> tuple[formations.Formation, np.ndarray]:
    """The formation and the start positions the scene options describe."""
    if args.positions:
        start = load_positions(args.positions)
        if args.vehicles is not None and args.vehicles != len(start):
            raise InputError(
                f"--vehicles {args.vehicles} but {args.positions} has {len(start)} positions"
            )
        n = check_plannable(len(start))
    else:
        n = size_at_least(paper.VEHICLES if args.vehicles is None else args.vehicles, 1)
        start = paper.random_start(check_plannable(n), args.seed, side=paper.start_side_for(n))
    return formations.make(args.formation, n, area_of(args, n)), start


def add_conversion_options(parser: argparse.ArgumentParser) -> None:
    """How the conversion is flown beyond its formation and mode: d0 and the reference tree."""
    add_d0_option(parser)
    parser.add_argument(
        "--tree",
        choices=[str(tree) for tree in TREES],
        default=str(Tree.STAR),
        help="leader mode: every follower follows the leader (star, the default) or the nearest "
        "slot closer to the leader (paper)",
    )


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
    """The SimParams the options of `add_sim_options` describe (InputError on nonsense)."""
    rule = rule_params(args)
    return SimParams(rule, args.collision_distance, args.max_slots, state_loss=args.state_loss)


def station_sim(args: argparse.Namespace, rule: RuleParams) -> SimParams:
    """How a ground station judges its phases, flying `rule`: the options of
    `add_sim_options(parser, batch=False)` (InputError on nonsense)."""
    return SimParams(rule, args.collision_distance, args.max_slots)
