"""`formation vehicles`: N simulated vehicles in one process (`vehicle_sim.fleet`), each its own
MAVLink system on its own UDP socket, as N `formation vehicle` processes would be; with --plain N
plain autopilots.

Like `formation vehicle` it loads only what a vehicle needs.
"""

from __future__ import annotations

import argparse

from protocol.errors import InputError, LinkError
from protocol.mavlink import is_vehicle_sysid
from vehicle_sim.command import add_flight_options, kind_config
from vehicle_sim.fleet import run_fleet
from vehicle_sim.options import add_plain_options, default_starts, point

DEFAULT_CONNECT = "udpout:127.0.0.1:14550"


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "vehicles", help="run N simulated vehicles in one process (N MAVLink systems over UDP)"
    )
    parser.add_argument("--count", type=int, required=True, metavar="N", help="how many")
    parser.add_argument(
        "--first-sysid",
        type=int,
        default=1,
        metavar="K",
        help="their system ids are K..K+N-1, within 1..250 (default 1)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ADDRESS",
        help=f"udpout:HOST:PORT of the GCS, once for all or once per vehicle in turn (default "
        f"{DEFAULT_CONNECT})",
    )
    parser.add_argument(
        "--start",
        type=point,
        action="append",
        metavar="X,Y",
        help="the next vehicle's start position, once per vehicle (default: vehicle K at point "
        "K of the seeded random start, as `formation vehicle`)",
    )
    add_flight_options(parser)
    add_plain_options(parser)
    return parser


def fleet_sysids(first: int, count: int) -> range:
    """The system ids first..first + count - 1; InputError unless all are vehicles'."""
    if count < 1:
        raise InputError(f"--count must be at least 1, got {count}")
    if not is_vehicle_sysid(first):
        raise InputError(f"--first-sysid must be in 1..250, got {first}")
    last = first + count - 1
    if not is_vehicle_sysid(last):
        raise InputError(
            f"--count {count} from --first-sysid {first} runs past system id 250 (to {last})"
        )
    return range(first, last + 1)


def each(option: str, values: list | None, count: int, default: object) -> list:
    """An option given for every vehicle: default for all when not given, one value for all, or
    one per vehicle in turn (InputError for another number of them)."""
    values = [default] if values is None else values
    if len(values) not in (1, count):
        raise InputError(f"{option} given {len(values)} times for {count} vehicles")
    return values * count if len(values) == 1 else values


def run(args: argparse.Namespace) -> int:
    sysids = fleet_sysids(args.first_sysid, args.count)
    connects = each("--connect", args.connect, len(sysids), DEFAULT_CONNECT)
    if args.start is None:  # vehicle K at point K, as `formation vehicle`
        starts = default_starts(args, sysids)
    elif len(args.start) != len(sysids):
        raise InputError(f"--start given {len(args.start)} times for {len(sysids)} vehicles")
    else:
        starts = args.start
    configs = [kind_config(args, s, start) for s, start in zip(sysids, starts, strict=True)]
    try:
        return run_fleet(configs, connects, args.signing_key, impairment=args.impair)
    except LinkError as exc:
        raise InputError(str(exc)) from None
